# The quick start: `make demo` and `make test` do all the set-up on a fresh machine.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
VALIDATOR := tools/gltf-validate/node_modules/.installed
# the web app's front end: web/ (TypeScript, three.js) built by vite into the package
WEB_DEPS := web/node_modules/.installed
WEB_SOURCES := web/index.html web/vite.config.ts web/tsconfig.json $(shell find web/src -type f 2>/dev/null)
STATIC := multimorph/server/static/index.html
CHROMIUM := /usr/bin/chromium

.PHONY: all web serve demo test bench sysdeps clean
.DEFAULT_GOAL := all

# `make`: the virtualenv with the package, and the web front end (rebuilt when web/ changes)
all: $(STAMP) web

# Debian packages for headless rendering (EGL + Mesa llvmpipe); installs only what is missing
sysdeps:
	bash scripts/install-system-deps.sh

$(STAMP): pyproject.toml scripts/install-system-deps.sh
	bash scripts/install-system-deps.sh
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test]"
	touch $(STAMP)

$(WEB_DEPS): web/package.json web/package-lock.json
	npm ci --prefix web --no-audit --no-fund --loglevel=error
	touch $(WEB_DEPS)

$(STATIC): $(WEB_DEPS) $(WEB_SOURCES)
	npm run --prefix web build
	touch $(STATIC)

web: $(STATIC)

# the web app on http://127.0.0.1:8765/ (MESHES="a.obj b.ply" adds meshes; ARGS="--port 0" etc.)
serve: $(STAMP) $(STATIC)
	$(VENV)/bin/multimorph serve $(MESHES) $(ARGS)

# Debian's Chromium for the web app's browser tests (Playwright drives it; it downloads no browser)
$(CHROMIUM):
	bash scripts/install-system-deps.sh --browser

# the Khronos glTF validator, used by the export tests
$(VALIDATOR): tools/gltf-validate/package-lock.json
	npm ci --prefix tools/gltf-validate --no-audit --no-fund --loglevel=error
	touch $(VALIDATOR)

# the thesis's example: 30 % cube, 20 % sphere, 50 % cylinder, made compatible, blended, animated
DEMO := out/demo
demo: $(STAMP)
	rm -rf $(DEMO) && mkdir -p $(DEMO)
	$(VENV)/bin/multimorph samples -o $(DEMO)/samples --resolution 24
	$(VENV)/bin/multimorph info $(DEMO)/samples/cube.obj $(DEMO)/samples/sphere.obj $(DEMO)/samples/cylinder.obj
	$(VENV)/bin/multimorph remesh $(DEMO)/samples/cube.obj $(DEMO)/samples/sphere.obj $(DEMO)/samples/cylinder.obj \
		-o $(DEMO)/set
	$(VENV)/bin/multimorph blend $(DEMO)/set --weights 30%,20%,50% --method weighted -o $(DEMO)/blend-30-20-50.obj
	$(VENV)/bin/multimorph blend $(DEMO)/set --point 0,0 --method weighted -o $(DEMO)/blend-centre.obj
	$(VENV)/bin/multimorph render $(DEMO)/blend-30-20-50.obj -o $(DEMO)/blend-30-20-50.png
	$(VENV)/bin/multimorph animate $(DEMO)/set --keys examples/three-shapes.xml -o $(DEMO)/three-shapes.mp4 \
		--method weighted --size 640x480
	$(VENV)/bin/multimorph export $(DEMO)/set --keys examples/three-shapes.xml -o $(DEMO)/three-shapes.glb
	@echo "demo written to $(DEMO)"

test: $(STAMP) $(VALIDATOR) $(STATIC) $(CHROMIUM)
	$(PY) -m pytest

bench: $(STAMP)
	for b in bench/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) out build *.egg-info tools/gltf-validate/node_modules web/node_modules multimorph/server/static
