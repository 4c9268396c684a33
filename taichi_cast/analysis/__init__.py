"""Analysis: what a run is watched for and what is reported about it, in plain numpy.

    health.py        the watchdog: judges the solver's health counters, raises InstabilityError
    defect_watch.py  DefectWatch (per-frame watches: melt through an STL mould's wall, air
                     trapped during the fill, the per-step defect maps) and the defect summary
    defects.py       the lattice analysis under them: melt cells, air regions, misrun regions
    summaries.py     fill, solidification, outflow, stage and enthalpy numbers for run.json
    feeding.py       feeding and shrinkage porosity over a finished run's frames (issue 19):
                     liquid regions fed or cut off, the pipe, the porosity per particle;
                     feeding_report.py its cavities, pipes and the run.json / summary numbers

Monitors are handed the counters, arrays and numbers they judge; none imports or reaches back
into the Simulation, and each owns (and resets) its own state. Nothing here imports Taichi, and
scipy is imported only where a defect analysis runs.
"""
