"""Foundry result maps and the history plot of a run, from its saved output (matplotlib).

    OUTDIR/result_maps.png   fill time, temperature at the end of fill, time to solid (t_solid)
                             and Niyama on the melt (2D: the section itself; 3D: the particles within
                             one spacing of the mid plane y = centre), the last region to freeze
                             marked
    OUTDIR/result_porosity.png  after the feeding analysis (analysis/feeding.py): the shrinkage
                             porosity and the pipe, the Niyama map beside it with Niyama < 1
                             (K s)^0.5/mm marked as a risk, and the numbers
    OUTDIR/history.png       fill fraction and mean (and lowest) melt temperature against time
    OUTDIR/result_solidification_3d.png   3D runs: the melt by when it became solid, iso view
    OUTDIR/result_surface_3d.png   3D runs: the casting's surface coloured by fill time and by
                             time to solid, from two cameras, the hot spot (last to freeze) marked

Snapshots keep particles in their original order and a pour only appends, so particle i of one
frame is particle i of every later frame: the temperature at the end of fill is read from the
frame at the fill time by index.
"""
import numpy as np

from ..kinds import MELT_KINDS, WALL
from .folder import RunFolder


def _frame_at(times: np.ndarray, t: float) -> int:
    """The index of the (first) frame nearest to time t."""
    best, best_dt = 0, 1e30
    for k, tk in enumerate(times):
        dt = abs(float(tk) - t)
        if dt < best_dt:
            best, best_dt = k, dt
    return best


def particle_maps(run_dir) -> dict:
    """Per melt particle of the last frame: position, fill time (its cell's first arrival),
    temperature at the end of fill, local solidification time t_solid and Niyama."""
    run = RunFolder(run_dir)
    summary = run.summary()
    last = run.frame(-1)
    melt = np.isin(last["kind"], MELT_KINDS)
    x = last["x"]
    fm = run.fill_map()
    arrival, origin, dx = fm["arrival"], fm["origin"], fm["dx"]
    idx = np.floor((x - origin) / dx).astype(int)
    ok = np.all((idx >= 0) & (idx < np.asarray(arrival.shape)), axis=1)
    fill_time = np.full(len(x), np.nan)
    fill_time[ok] = arrival[tuple(idx[ok].T)]
    fill_time[fill_time < 0] = np.nan
    t_fill = summary.get("fill_time_s")
    T_fill = np.full(len(x), np.nan)
    if t_fill is not None:
        T = run.frame(_frame_at(run.frame_times(), t_fill), ("T",))["T"]
        T_fill[:len(T)] = T
    t_solid = np.where(last["t_solid"] >= 0, last["t_solid"], np.nan)
    extra = {k: last[k][melt] for k in ("porosity", "pipe") if k in last}  # feeding analysis
    return {"x": x[melt], "fill_time": fill_time[melt], "T_end_of_fill": T_fill[melt], **extra,
            # Niyama (K s)^0.5 / m -> the customary (K s)^0.5 / mm
            "t_solid": t_solid[melt], "niyama": last["niyama"][melt] / 1000.0,
            "T_end": last["T"][melt].astype(np.float64),
            "dx": dx, "t_fill": t_fill}


def result_maps(run_dir, picture=None) -> str:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = RunFolder(run_dir)
    maps = particle_maps(folder.path)
    run = folder.manifest()
    last_t = run.get("simulated_time", 0.0)
    x = maps["x"]
    dim = x.shape[1]
    if dim == 3:
        # a section: the particles within one spacing of the mid plane y = centre
        yc = 0.5 * (x[:, 1].min() + x[:, 1].max())
        sel = np.abs(x[:, 1] - yc) < maps["dx"]
        px, pz = x[sel, 0], x[sel, 2]
        where = f"section y = {yc * 1000:.1f} mm"
    else:
        sel = np.ones(len(x), bool)
        px, pz = x[:, 0], x[:, 1]
        where = "2D section"
    panels = [("fill_time", "fill time (s)", "viridis"),
              ("T_end_of_fill", "T at end of fill (°C)", "inferno"),
              ("t_solid", "solid at (s, from the start)", "magma"),
              ("niyama", f"Niyama ((K s)^0.5 / mm), < {NIYAMA_RISK:g} marked", "RdYlGn")]
    if not run.get("fill", {}).get("applies", True):
        panels = panels[2:]            # no pour or shot: no fill to map
    # a map that has nothing to show (the melt never solid, say) is left out, not drawn empty
    panels = [pn for pn in panels if not np.all(np.isnan(maps[pn[0]][sel]))]
    if not panels:                     # nothing solid yet (a short run): where the melt stands
        panels = [("T_end", f"T at t = {float(last_t):.3g} s (°C)", "inferno")]
    rows, cols = (2, 2) if len(panels) > 2 else (1, len(panels))
    fig, axes = plt.subplots(rows, cols, figsize=(12, 7.5) if rows == 2 else (6 * cols, 4.5),
                             squeeze=False)
    for ax in axes.ravel()[len(panels):]:
        ax.set_visible(False)
    last = run.get("solidification", {}).get("last_to_freeze")
    mm = 1000.0
    size = max(1.0, 3000.0 / max(len(px), 1) ** 0.5)
    for ax, (key, label, cmap) in zip(axes.ravel(), panels):
        v = maps[key][sel]
        if np.all(np.isnan(v)):
            ax.text(0.5, 0.5, f"{label}:\nnot available in this run", ha="center", va="center",
                    transform=ax.transAxes)
        elif key == "niyama":
            niyama_panel(ax, fig, px * mm, pz * mm, v, size, marker="o")
        else:
            sc = ax.scatter(px * mm, pz * mm, c=v, s=size, cmap=cmap, vmin=np.nanmin(v),
                            vmax=np.nanmax(v), linewidths=0)
            fig.colorbar(sc, ax=ax, label=label, shrink=0.85)
        if key == "t_solid" and last:
            c = last["centroid_m"]
            ax.plot(c[0] * mm, c[-1] * mm, "x", color="cyan", ms=10, mew=2)
            ax.annotate("last to freeze", (c[0] * mm, c[-1] * mm), color="cyan", xytext=(5, 5),
                        textcoords="offset points", fontsize=8)
        ax.set_aspect("equal")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel(("z" if dim == 3 else "y") + " (mm)")
        ax.set_title(label)
    fig.suptitle(f"{run['case']}: result maps ({where})")
    return _save(fig, picture or folder.result_maps_picture)


# below this Niyama ((K s)^0.5 / mm) an A356 casting risks dispersed shrinkage porosity (the
# customary threshold for aluminium alloys; Niyama et al. 1982 gave ~1 for steel)
NIYAMA_RISK = 1.0


def niyama_panel(ax, fig, px, pz, niyama, size, marker) -> bool:
    """Niyama ((K s)^0.5 / mm) at the points (px, pz) mm on a scale of 0 .. 3x the risk
    threshold (a scale set by the few largest values, 80 and more where the gradient is steep,
    would paint the risk side red), Niyama < NIYAMA_RISK marked with its share of the points;
    False where no point has a value (the melt not solid)."""
    ok = np.isfinite(niyama)
    if not ok.any():
        return False
    hi = min(float(np.nanpercentile(niyama[ok], 99)), 3.0 * NIYAMA_RISK)
    sc = ax.scatter(px[ok], pz[ok], c=niyama[ok], s=size, cmap="RdYlGn", vmin=0.0,
                    vmax=max(hi, 1e-9), linewidths=0, marker=marker)
    fig.colorbar(sc, ax=ax, label="Niyama ((K s)^0.5 / mm)", shrink=0.85, extend="max")
    risk = ok & (niyama < NIYAMA_RISK)
    if risk.any():
        ax.scatter(px[risk], pz[risk], s=size * 0.3, marker="x", color="k", linewidths=0.3,
                   label=f"Niyama < {NIYAMA_RISK:g}: {100 * risk.sum() / ok.sum():.0f} % of "
                         f"the section")
        ax.legend(loc="lower left", fontsize=8)
    return True


def porosity_maps(run_dir, picture=None) -> str | None:
    """result_porosity.png: the porosity (volume fraction per particle) and the pipe of the
    feeding analysis, and the Niyama map with Niyama < NIYAMA_RISK marked, side by side (2D: the
    section; 3D: the particles within one spacing of the plane y through the largest cavity, or
    the centre), with the numbers of run.json's `feeding`. None when the run has no analysis."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = RunFolder(run_dir)
    if not folder.has_frames() or not folder.manifest_path.exists():
        return None
    run = folder.manifest()
    report = run.get("feeding") or {}
    with np.load(folder.frames()[-1], allow_pickle=False) as z:
        analysed = "porosity" in z.files
    if not report.get("analysed") or not analysed:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2))
    where = porosity_panels(folder, axes[0], axes[1], fig)
    fig.text(0.01, 0.01, porosity_text(report), fontsize=9, va="bottom", family="monospace")
    fig.suptitle(f"{run['case']}: feeding and shrinkage porosity ({where})")
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    target = str(picture or folder.porosity_picture)
    fig.savefig(target, dpi=100)
    plt.close(fig)
    return target


def porosity_panels(folder: RunFolder, ax_porosity, ax_niyama, fig, size=None) -> str:
    """Draw a run's porosity and pipe on one axis and its Niyama map, risk marked, on another;
    returns where the section is. The last frame must hold `porosity` (the feeding analysis)."""
    from matplotlib.colors import PowerNorm

    report = folder.manifest().get("feeding") or {}
    last = folder.frame(-1)
    melt = np.isin(last["kind"], MELT_KINDS)
    x = last["x"][melt]
    por, pipe = last["porosity"][melt], last["pipe"][melt]
    niyama = last["niyama"][melt] / 1000.0             # (K s)^0.5 / m -> / mm
    dx = float(folder.fill_map()["dx"])
    dim = x.shape[1]
    if dim == 3:
        regions = report.get("porosity_regions") or []
        yc = (regions[0]["centroid_m"][1] if regions
              else 0.5 * (x[:, 1].min() + x[:, 1].max()))
        sel = np.abs(x[:, 1] - yc) < dx
        where = f"section y = {yc * 1000:.1f} mm"
    else:
        sel = np.ones(len(x), bool)
        where = "2D section"
    mm = 1000.0
    size = size or max(1.0, 3000.0 / max(int(sel.sum()), 1) ** 0.5)
    ax = ax_porosity
    sc = ax.scatter(x[sel, 0] * mm, x[sel, -1] * mm, c=por[sel], s=size, cmap="YlOrRd",
                    norm=PowerNorm(0.5, 0.0, 1.0), linewidths=0, marker="s")
    fig.colorbar(sc, ax=ax, label="porosity (volume fraction)", shrink=0.85)
    drained = sel & (pipe > 0)
    if drained.any():
        ax.scatter(x[drained, 0] * mm, x[drained, -1] * mm, s=size, marker="s", linewidths=0,
                   color=(0.3, 0.6, 1.0), alpha=np.clip(pipe[drained], 0.15, 1.0),
                   label="pipe (drained into the casting)")
    # the cavities the particles resolve (at least 2 spacings each way) ringed; smaller pockets
    # are below the resolution and counted as dispersed (analysis/feeding_report.py)
    for k, r in enumerate(report.get("porosity_regions") or []):
        c = np.asarray(r["centroid_m"]) * mm
        if dim == 3 and abs(c[1] / mm - yc) > 2 * dx:       # not in this section
            continue
        ax.plot(c[0], c[-1], "o", mfc="none", mec="k", mew=1.2, ms=8 + 2 * np.sqrt(r["cells"]),
                label="shrinkage cavity (at least 2 spacings across)" if k == 0 else None)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="lower left", fontsize=8)
    ax.set_title("shrinkage porosity and pipe")
    ax = ax_niyama
    if not niyama_panel(ax, fig, x[sel, 0] * mm, x[sel, -1] * mm, niyama[sel], size, marker="s"):
        ax.text(0.5, 0.5, "Niyama: not available (melt not solid)", ha="center",
                va="center", transform=ax.transAxes)
    ax.set_title(f"Niyama, < {NIYAMA_RISK:g} (K s)^0.5/mm marked")
    for ax in (ax_porosity, ax_niyama):
        ax.set_aspect("equal")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel(("z" if x.shape[1] == 3 else "y") + " (mm)")
    return where


def porosity_text(report: dict) -> str:
    """The feeding numbers as two lines of text (units: cm3, or cm2 of the section in 2D)."""
    from ..analysis.feeding_report import volume_unit
    unit, scale = volume_unit(report["dim"])
    lines = [f"shrinkage {report['shrinkage_m3'] * scale:.3g} {unit}: porosity "
             f"{report['porosity_m3'] * scale:.3g} {unit} ({report['macro_porosity_m3'] * scale:.3g}"
             f" in {report['regions']} cavit{'y' if report['regions'] == 1 else 'ies'}), pipe "
             f"{report['pipe_m3'] * scale:.3g} {unit}"
             + (f" {report['pipe_depth_m'] * 1e3:.3g} mm deep" if report['pipe_depth_m'] else "")
             + f"; balance {100 * report['balance']['relative_error']:+.2g} %"]
    regions = report.get("porosity_regions") or []
    more = []
    if regions:
        r = regions[0]
        c = ", ".join(f"{v * 1e3:.0f}" for v in r["centroid_m"])
        more.append(f"largest cavity {r['volume_m3'] * scale:.3g} {unit} at ({c}) mm")
    pockets = report.get("pockets_below_resolution") or {}
    if pockets.get("count"):
        n = pockets["count"]
        more.append(f"{n} pocket{'s' if n > 1 else ''} smaller than 2 spacings across "
                    f"({pockets['volume_m3'] * scale:.3g} {unit}): below the resolution, counted "
                    f"as dispersed")
    if more:
        lines.append("; ".join(more))
    if not report.get("complete"):
        lines.append("the melt is not all solid at the end: incomplete")
    return "\n".join(lines)


def solidification_view(run_dir, picture=None, size=(1280, 720), arch="cpu") -> str | None:
    """3D runs: the melt coloured by when it became solid, iso view with the near half of the
    mould cut away, the last region to freeze in the colour bar's bright end."""
    from .colours import colour_map, overlay
    from .pictures import cutaway
    from .render import Renderer, camera_preset, lift

    run = RunFolder(run_dir)
    snap = run.frame(-1)
    if snap["x"].shape[1] != 3:
        return None
    kind = snap["kind"]
    melt = np.isin(kind, MELT_KINDS)
    t_solid = np.where(snap["t_solid"] >= 0, snap["t_solid"], np.nan)
    if not melt.any() or np.all(np.isnan(t_solid[melt])):
        return None
    pts = lift(snap["x"])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    w, h = size
    cam = camera_preset("iso", lo, hi, w / h)
    keep = (melt | (kind == WALL)) & cutaway(pts, kind, cam, 0.5 * (lo + hi))
    lut = colour_map("magma")
    scale = (float(np.nanmin(t_solid[melt])), float(np.nanmax(t_solid[melt])))
    t = np.clip((np.nan_to_num(t_solid, nan=scale[1]) - scale[0])
                / max(scale[1] - scale[0], 1e-30), 0, 1)
    cols = lut[(t * 255).astype(int)]
    cols[kind == WALL] = 0.62
    case = run.manifest()["case"]
    ren = Renderer(w, h, int(keep.sum()), arch=arch)
    dx = run.numbers().spacing
    img = ren.render(pts[keep], cols[keep], 0.5 * dx, cam)
    img = overlay(img, [case, "solid at (s from the start)"], scale, lut, "t solid (s)")
    import imageio.v2 as iio
    target = str(picture or run.solidification_picture)
    iio.imwrite(target, img)
    return target


SURFACE_VIEWS = {"front left": np.array([1.0, -1.3, 0.9]),
                 "back right": np.array([-1.0, 1.3, 0.9])}


def surface_maps(run_dir, picture=None, size=(1280, 720), arch="cpu") -> str | None:
    """3D runs: the casting's surface (post/surface.py, the last frame's melt) coloured by fill
    time and by time to solid, seen from two cameras (2 x 2 tiles), the hot spot (the last
    region to freeze, from run.json) marked with its time. None for 2D runs, runs without melt
    or without pysplashsurf."""
    from PIL import Image, ImageDraw

    from .colours import colour_map, overlay, value_colours
    from .render import Camera, Renderer, project
    from .surface import SurfaceError, reconstruct
    run = RunFolder(run_dir)
    if not run.has_frames() or run.frame(-1, ("x",))["x"].shape[1] != 3:
        return None
    maps = particle_maps(run.path)
    if not len(maps["x"]):
        return None
    numbers = run.numbers()
    dx, ratio = numbers.spacing, numbers.smoothing_ratio
    panels = [("fill_time", "fill time (s)", "viridis"), ("t_solid", "t solid (s)", "magma")]
    values = {}
    for key, _, _ in panels:
        v = maps[key]
        # never reached / not yet solid: the scale's top (latest), so it reads as 'last'
        top = float(np.nanmax(v)) if np.isfinite(v).any() else 0.0
        values[key] = np.where(np.isfinite(v), v, top)
    try:
        surf = reconstruct(maps["x"], dx, ratio, values)
    except (SurfaceError, ImportError):     # no surface here (or no pysplashsurf): no picture
        return None
    if surf.empty:
        return None
    w, h = size
    tw, th = (w // 2) // 2 * 2, (h // 2) // 2 * 2
    ren = Renderer(tw, th, 1, arch=arch)
    lo, hi = surf.vertices.min(axis=0), surf.vertices.max(axis=0)
    centre = 0.5 * (lo + hi)
    radius = 0.5 * float(np.linalg.norm(hi - lo))
    sol = run.manifest().get("solidification", {})
    last = sol.get("last_to_freeze")
    canvas = Image.new("RGB", (2 * tw, 2 * th))
    for row, (key, label, cmap) in enumerate(panels):
        lut = colour_map(cmap)
        v = maps[key]
        scale = ((float(np.nanmin(v)), float(np.nanmax(v))) if np.isfinite(v).any()
                 else (0.0, 1.0))
        colours = value_colours(surf.point_data[key], scale, lut)
        for col, (view, direction) in enumerate(SURFACE_VIEWS.items()):
            direction = direction / np.linalg.norm(direction)
            dist = radius / np.sin(np.radians(35.0) / 2) * 1.05
            cam = Camera(eye=tuple(centre + dist * direction), target=tuple(centre))
            img = ren.render(np.zeros((0, 3)), np.zeros((0, 3)), 0.0, cam,
                             mesh=(surf.vertices, surf.triangles, colours, surf.normals))
            lines = [f"{numbers.name}: {label}", f"casting surface, {view}"]
            if not np.isfinite(v).any():
                lines.append("not reached in this run")
            if key == "t_solid" and last:
                t_end = sol.get("time_to_full_solidification_s")
                lines.append("+ hot spot: last to freeze"
                             + (f", solid at {t_end:.0f} s" if t_end is not None else ""))
            tile = Image.fromarray(overlay(img, lines, scale, lut, label))
            if key == "t_solid" and last:
                # the hot spot lies inside the casting: its projection, marked through the skin
                sx, sy = project(last["centroid_m"], cam, tw, th)[0][0]
                draw = ImageDraw.Draw(tile)
                arm = max(6, th // 30)
                for dxy in ((arm, 0), (0, arm)):
                    draw.line([(sx - dxy[0], sy - dxy[1]), (sx + dxy[0], sy + dxy[1])],
                              fill=(0, 230, 255), width=3)
            canvas.paste(tile, (col * tw, row * th))
    target = str(picture or run.surface_maps_picture)
    canvas.save(target)
    return target


def history_plot(run_dir, picture=None) -> str:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = RunFolder(run_dir)
    run = folder.manifest()
    raw = run.get("history", {}).get("rows") or _history_from_frames(folder, run)
    rows = np.array([[np.nan if v is None else v for v in r] for r in raw], float)
    rates = np.asarray(run.get("fill", {}).get("pourer", {}).get("rate_history") or [], float)
    if len(rates) > 1:
        # a regulated pour (solver/pour.py): its planned and actual rate below the history
        fig, (ax, ax_rate) = plt.subplots(2, 1, figsize=(8, 6.0),
                                          gridspec_kw={"height_ratios": [3, 1.4]})
        _pour_rate_panel(ax_rate, rates)
    else:
        fig, ax = plt.subplots(figsize=(8, 4.2))
    t = rows[:, 0]
    scale_ms = t.max() < 2.0
    tt = t * 1000 if scale_ms else t
    pour = run.get("fill", {}).get("applies", True)
    if pour:                           # a released block has no fill to draw
        ax.plot(tt, rows[:, 1] * 100, color="tab:blue", label="fill fraction")
    ax.plot(tt, rows[:, 4] * 100, color="tab:green", ls="--", label="solid fraction (mass)")
    ax.set_xlabel("time (ms)" if scale_ms else "time (s)")
    ax.set_ylabel("%")
    ax.set_ylim(0, 105)
    ax2 = ax.twinx()
    ax2.plot(tt, rows[:, 2], color="tab:red", label="mean melt T")
    ax2.plot(tt, rows[:, 3], color="tab:red", ls=":", label="lowest melt T")
    ax2.set_ylabel("°C")
    lines = ax.get_lines() + ax2.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], loc="center right", fontsize=8)
    t_fill = run.get("fill", {}).get("fill_time_s")
    if t_fill and t.max() > 50 * t_fill:
        # the fill and the solidification on one axis: linear through the fill, log after it
        for a in (ax, ax2):
            a.set_xscale("symlog", linthresh=t_fill * (1000 if scale_ms else 1))
    ax.set_title(f"{run['case']}: " + ("fill and melt temperature" if pour
                                        else "solid fraction and melt temperature"))
    return _save(fig, picture or folder.history_picture)


def _pour_rate_panel(ax, rates: np.ndarray):
    """run.json fill.pourer.rate_history ([t, planned, actual kg/s] per frame) over the pour:
    the pourer's throttle shows as the actual rate below the planned one."""
    poured = np.flatnonzero((rates[:, 1] > 0) | (rates[:, 2] > 0))
    end = min(int(poured[-1]) + 2, len(rates)) if len(poured) else len(rates)
    t = rates[:end, 0]
    ax.step(t, rates[:end, 1], where="post", color="tab:gray", ls="--", label="planned")
    # the actual rate is the mass emitted between two frames over their interval: it belongs
    # to the interval that ends at its frame
    ax.step(t, rates[:end, 2], where="pre", color="tab:orange", label="actual")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("pour rate (kg/s)")
    ax.set_ylim(bottom=0)
    ax.legend(loc="upper right", fontsize=8)


def _history_from_frames(folder: RunFolder, run: dict) -> list:
    """The history of a run written before run.json kept one: from its frames."""
    fill = {round(t, 9): f for t, f in run.get("fill", {}).get("history", [])}
    rows = []
    for f in folder.frames():
        snap = folder.read_frame(f, ("t", "kind", "T", "fs", "mass"))
        t = float(snap["t"])
        rows.append(history_row(snap, fill.get(round(t, 9), np.nan)))
    return rows or [[0, 0, None, None, None]]


def history_row(snap: dict, fill_fraction: float) -> list:
    """[t, fill fraction, melt T mean (mass-weighted), melt T min, solid fraction mean] of a
    snapshot; None for the melt values while there is no melt yet."""
    melt = np.isin(snap["kind"], MELT_KINDS)
    row = [float(snap["t"]), fill_fraction, None, None, None]
    if melt.any():
        w = snap["mass"][melt].astype(np.float64)
        row[2:] = [float(np.average(snap["T"][melt], weights=w)), float(snap["T"][melt].min()),
                   float(np.average(snap["fs"][melt], weights=w))]
    return row


def _save(fig, target) -> str:
    import matplotlib.pyplot as plt
    fig.tight_layout()
    fig.savefig(str(target), dpi=100)
    plt.close(fig)
    return str(target)
