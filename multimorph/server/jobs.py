"""The server's one background job at a time (a correspondence or a video), with its progress.

A job runs the library in a thread; the library's progress callbacks move `stage` and `fraction`
(0..1, never backwards), which GET /api/job reports while the request threads stay free.
"""

from __future__ import annotations

import threading
import traceback

from ..errors import MultimorphError
from .session import Conflict, log

# share of the whole run each stage takes (roughly, from bench runs); "align" reports nothing,
# so it is entered when the last embedding is done
STAGES = {
    "remesh": {"embed": 0.3, "align": 0.3, "locate": 0.15, "refine": 0.1, "distance": 0.15},
    "merge": {"embed": 0.25, "align": 0.15, "overlay": 0.45, "distance": 0.15},
}


class Job:
    """kind "correspond" | "video"; state "running" | "done" | "failed"."""

    def __init__(self, kind):
        self.kind = kind
        self.state, self.stage, self.fraction = "running", "start", 0.0
        self.error, self.result = None, None
        self.lock = threading.Lock()
        self.thread = None

    def update(self, stage, fraction) -> None:
        with self.lock:
            self.stage = stage
            self.fraction = min(1.0, max(self.fraction, float(fraction)))

    def public(self) -> dict:
        with self.lock:
            return {"kind": self.kind, "state": self.state, "stage": self.stage,
                    "fraction": self.fraction, "error": self.error, "result": self.result}

    def wait(self, timeout=None) -> bool:
        """Wait for the thread to end (tests and shutdown); True when it has."""
        if self.thread is not None:
            self.thread.join(timeout)
        return self.state != "running"


class StageProgress:
    """progress(stage, done, total) of make_compatible -> the job's stage and overall fraction."""

    def __init__(self, job: Job, correspondence: str):
        self.job = job
        self.shares = STAGES[correspondence]
        self.starts, at = {}, 0.0
        for stage, share in self.shares.items():
            self.starts[stage], at = at, at + share

    def __call__(self, stage, done, total):
        if stage not in self.shares:
            self.job.update(stage, self.job.fraction)
            return
        part = done / total if total else 0.0
        if stage == "embed" and total and done >= total:
            stage, part = "align", 0.0
        # up to 0.97: saving the set is the last step
        self.job.update(stage, 0.97 * (self.starts[stage] + self.shares[stage] * min(1.0, part)))


class Jobs:
    """The slot for the one job; `start` refuses (Conflict) while one runs."""

    def __init__(self):
        self.current: Job | None = None
        self.lock = threading.Lock()

    def public(self):
        job = self.current
        return job.public() if job is not None else None

    def running(self) -> bool:
        job = self.current
        return job is not None and job.state == "running"

    def start(self, kind, work, result=None) -> Job:
        """Run work(job) in a thread; on success the job is done with `result`."""
        with self.lock:
            if self.running():
                raise Conflict(f"a {self.current.kind} job is running; wait for it to finish")
            job = self.current = Job(kind)

        def run():
            try:
                work(job)
            except MultimorphError as exc:
                with job.lock:
                    job.state, job.error = "failed", " ".join(str(exc).split())
                return
            except Exception as exc:  # never lost, never sent as a traceback
                frame = traceback.extract_tb(exc.__traceback__)[-1]
                log(f"{kind} job failed: {type(exc).__name__}: {exc} (at {frame.filename}:{frame.lineno})")
                with job.lock:
                    job.state, job.error = "failed", f"internal error ({type(exc).__name__}); see the server log"
                return
            with job.lock:
                job.state, job.stage, job.fraction, job.result = "done", "done", 1.0, result

        job.thread = threading.Thread(target=run, name=f"multimorph-{kind}", daemon=True)
        job.thread.start()
        return job
