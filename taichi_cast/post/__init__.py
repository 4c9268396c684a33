"""After a run: everything that reads a run folder rather than a live Simulation. `folder`
(RunFolder) is the output-folder contract, the one place that knows its file names, writes them
atomically and reads them back; `render` is the headless Taichi renderer (spheres, flat discs,
triangles), `colours` the colour modes and overlays, `pictures` a frame's picture (particles or
the melt's surface, the mould cut open) and a run's videos, `surface` the melt's surface
(splashsurf) and its meshes; `results` the foundry result maps and history plot; `montage` side-by-side pictures of
several runs (a sweep's variants); `paraview` the VTU / PVD export; `outputs` what a finished
run's [render] asks for, drawn (the runner calls its render_outputs). The same pictures come out
whether the run is live or long finished.
"""
