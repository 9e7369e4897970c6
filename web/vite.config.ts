import { defineConfig } from "vite";

// Built into the Python package, which serves it at "/" (no CDN, no fonts, nothing fetched at run time).
export default defineConfig({
  base: "./",
  build: {
    outDir: "../multimorph/server/static",
    emptyOutDir: true,
    chunkSizeWarningLimit: 1000,
  },
});
