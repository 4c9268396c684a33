"""Reliability: a run killed with SIGKILL resumes from its checkpoint to the very frames of an
uninterrupted run (with the pour going on across the kill), a damaged checkpoint is skipped,
SIGINT stops at a frame with playable videos and a resumable checkpoint, an existing output
folder is not clobbered, a full disk ends the run cleanly, and the manifest records what
reproduces a run."""
import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from taichi_cast.run import checkpoint
from taichi_cast.case import load_case
from taichi_cast.errors import TaichiCastError
from taichi_cast.post.folder import FRAME_PATTERN, RunFolder, legacy_checkpoint_name

HERE = Path(__file__).parent
POUR = HERE / "cases" / "tiny_pour_2d.toml"
COOL = HERE / "cases" / "tiny_cooling_2d.toml"
# the pour to 0.06 s: 7 frames, a checkpoint at each
QUICK = ["--set", "end_time=0.06"]


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "taichi_cast.cli", *args], capture_output=True,
                          text=True, timeout=300, **kw)


def _start(out: Path, env, *extra):
    return subprocess.Popen([sys.executable, "-m", "taichi_cast.cli", "run", str(POUR), "--out",
                             str(out), "--quiet", *QUICK, *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _wait_for(path: Path, proc, timeout=120):
    t0 = time.time()
    while not path.exists():
        assert proc.poll() is None, proc.communicate()[1]
        assert time.time() - t0 < timeout, f"{path} never appeared"
        time.sleep(0.02)


def _frames(out: Path):
    return sorted(RunFolder(out).frames_dir.glob(FRAME_PATTERN))


def _same_frames(a: Path, b: Path):
    fa, fb = _frames(a), _frames(b)
    assert [f.name for f in fa] == [f.name for f in fb]
    for x, y in zip(fa, fb):
        with np.load(x) as A, np.load(y) as B:
            assert A.files == B.files
            for k in A.files:
                assert np.array_equal(A[k], B[k], equal_nan=True), (x.name, k)


def test_sigkill_then_resume_gives_the_uninterrupted_frames(tmp_path, killed_run_env):
    whole = tmp_path / "whole"
    r = _cli("run", str(POUR), "--out", str(whole), "--quiet", "--no-render", *QUICK,
             env=killed_run_env)
    assert r.returncode == 0, r.stderr
    m = RunFolder(whole).manifest()
    assert m["frames"] == 7 and m["fill"]["particles_emitted"] > 0
    # the manifest records what reproduces the run
    import hashlib

    from taichi_cast.case import dump_case
    case = load_case(POUR, ["end_time=0.06"])
    assert m["case_sha256"] == hashlib.sha256(dump_case(case).encode()).hexdigest()
    assert m["arch"] == "cpu" and m["versions"]["taichi"].startswith("1.7")
    assert "seed" in m and m["random_numbers"] == "none drawn"

    cut = tmp_path / "cut"
    proc = _start(cut, killed_run_env, "--no-render")
    _wait_for(RunFolder(cut).frame_path(4), proc)
    proc.kill()                                       # SIGKILL: no chance to tidy up
    proc.communicate()
    kept = checkpoint.checkpoints(RunFolder(cut).checkpoints_dir)
    assert kept and len(kept) <= 2                    # the last two are kept
    # the newest checkpoint is damaged (cut short, as by a crash while it was written):
    # it is detected and the one before is used; at most one interval more is recomputed
    newest = kept[-1]
    if len(kept) == 2:
        data = newest.read_bytes()
        newest.write_bytes(data[: len(data) // 2])
        assert checkpoint.read(newest) is None
    # a resumed run must be asked for: the folder is not clobbered by accident; nor is it
    # resumed with another case (both refused before anything is built)
    from taichi_cast.run.runner import run_case
    with pytest.raises(TaichiCastError, match="already holds a run.*--resume"):
        run_case(load_case(POUR, ["end_time=0.06"]), cut, quiet=True, render=False)
    with pytest.raises(TaichiCastError, match="case differs"):
        run_case(load_case(POUR, ["end_time=0.07"]), cut, quiet=True, render=False, resume=True)
    r = _cli("run", str(POUR), "--out", str(cut), "--quiet", "--no-render", "--resume", *QUICK,
             env=killed_run_env)
    assert r.returncode == 0, r.stderr
    m = RunFolder(cut).manifest()
    assert m["status"].startswith("completed (filled ") and m["resumed"]["frame"] >= 2
    assert m["resumed"]["t"] >= 0.02                  # the pour was under way
    if len(kept) == 2:
        assert m["resumed"]["skipped_damaged"] == [str(newest)]
    assert len(m["history"]["rows"]) == 7
    _same_frames(whole, cut)


def test_sigint_stops_at_a_frame_with_playable_video_and_resumes(tmp_path, killed_run_env):
    out = tmp_path / "int"
    proc = _start(out, killed_run_env)
    run = RunFolder(out)
    _wait_for(run.frame_path(3), proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert "Resume with: taichi-cast run" in err and "--resume" in err
    m = run.manifest()
    s = run.summary()
    assert m["status"] == "interrupted" and s["status"] == "interrupted"
    assert m["checkpoints"] and m["frames"] == len(_frames(out)) < 7
    import imageio.v2 as iio
    assert iio.get_reader(run.video_path("temperature")).count_frames() == m["frames"]
    # the resume line works as printed
    line = err[err.index("Resume with: ") + len("Resume with: "):].strip().split()
    assert line[:2] == ["taichi-cast", "run"]
    r = _cli(*line[1:], "--quiet", env=killed_run_env)
    assert r.returncode == 0, r.stderr
    m = run.manifest()
    assert m["status"].startswith("completed (filled ") and m["frames"] == 7
    assert iio.get_reader(run.video_path("temperature")).count_frames() == 7


def test_overwrite_replaces_and_refusal_keeps(tmp_path):
    out = tmp_path / "o"
    # no render: what is replaced or refused is the run's folder, rendered or not
    args = ["run", str(COOL), "--out", str(out), "--quiet", "--end-time", "0.5", "--no-render"]
    assert _cli(*args).returncode == 0
    first = RunFolder(out).manifest_path.read_text()
    r = _cli(*args)
    assert r.returncode == 2 and "--overwrite" in r.stderr
    assert RunFolder(out).manifest_path.read_text() == first    # untouched
    (out / "notes.txt").write_text("mine")
    r = _cli(*args, "--overwrite")
    assert r.returncode == 0, r.stderr
    assert (out / "notes.txt").read_text() == "mine"  # only the run's own files are replaced
    r = _cli(*args, "--resume", "--overwrite")
    assert r.returncode == 2 and "one of them" in r.stderr
    r = _cli("run", str(COOL), "--out", str(tmp_path / "new"), "--resume")
    assert r.returncode == 2 and "no valid checkpoint" in r.stderr


def test_disk_full_ends_cleanly_with_what_was_written(tmp_path, monkeypatch):
    from taichi_cast.post.folder import RunFolder
    from taichi_cast.run import runner
    real = RunFolder.write_frame
    calls = {"n": 0}

    def failing(self, k, snap):
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError(errno.ENOSPC, "No space left on device", str(self.frame_path(k)))
        real(self, k, snap)

    monkeypatch.setattr(RunFolder, "write_frame", failing)
    out = tmp_path / "full"
    with pytest.raises(TaichiCastError, match="disk .* is full.*--resume"):
        runner.run_case(load_case(COOL), out, quiet=True, render=False)
    m = RunFolder(out).manifest()                      # complete, readable
    assert m["status"] == "failed (disk)" and m["frames"] == 2
    for f in _frames(out):
        with np.load(f) as z:
            assert len(z["x"]) > 0
    assert not list(RunFolder(out).frames_dir.glob("*.tmp*"))


def test_checkpoint_file_round_trip_and_damage(tmp_path):
    p = tmp_path / legacy_checkpoint_name(1)
    checkpoint.write(p, {"format": checkpoint.FORMAT, "a": np.arange(5)})
    assert np.array_equal(checkpoint.read(p)["a"], np.arange(5))
    raw = bytearray(p.read_bytes())
    raw[-1] ^= 0xFF                                   # one flipped byte
    p.write_bytes(bytes(raw))
    assert checkpoint.read(p) is None
    (tmp_path / legacy_checkpoint_name(2)).write_bytes(b"not a checkpoint")
    assert checkpoint.read(tmp_path / legacy_checkpoint_name(2)) is None
    assert checkpoint.latest(tmp_path) is None


def test_a_tampered_checkpoint_is_skipped_for_the_one_before(tmp_path):
    """A checkpoint with one byte changed (a number, or a zip header field that no reader
    checks) or cut short fails its SHA-256 and the one before is used."""
    folder = RunFolder(tmp_path).checkpoints_dir
    for k in (3, 4):
        checkpoint.write(checkpoint.path_for(folder, k),
                         {"format": checkpoint.FORMAT, "frame": k, "x": np.arange(6.0) * k})
    newest = checkpoint.path_for(folder, 4)
    assert checkpoint.read(newest)["frame"] == 4
    good = newest.read_bytes()
    at = good.index((np.arange(6.0) * 4).tobytes()) + 17      # inside x[2]
    for offset in (at, 10):              # a number; the first member's modification time
        raw = bytearray(good)
        raw[offset] ^= 0x01
        newest.write_bytes(bytes(raw))
        if offset == 10:                 # numpy alone would read this file as it was
            with np.load(newest, allow_pickle=False) as z:
                assert np.array_equal(z["x"], np.arange(6.0) * 4)
        path, payload, skipped = checkpoint.latest(folder)
        assert path == checkpoint.path_for(folder, 3) and payload["frame"] == 3
        assert skipped == [newest]
        assert np.array_equal(payload["x"], np.arange(6.0) * 3)
    newest.write_bytes(good[: len(good) // 2])
    assert checkpoint.read(newest) is None
    assert checkpoint.latest(folder)[0] == checkpoint.path_for(folder, 3)


def test_a_checkpoint_holding_pickled_data_is_refused_without_running_it(tmp_path):
    """Opening a checkpoint never unpickles: a pickle under a checkpoint's name, an .npz with a
    pickled (object) member, and an old format-1 checkpoint (a pickle behind TCCKPT01) are not
    read, and code in them does not run; --resume says why and what to do."""
    import hashlib
    import io
    import pickle
    import zipfile

    marker = tmp_path / "code_ran"

    class Payload:
        def __reduce__(self):                # unpickling would create the marker folder
            return (os.mkdir, (str(marker),))

    blob = pickle.dumps({"format": checkpoint.FORMAT, "x": Payload()})
    folder = RunFolder(tmp_path / "run").checkpoints_dir
    folder.mkdir(parents=True)
    raw = checkpoint.path_for(folder, 2)
    raw.write_bytes(blob)
    assert checkpoint.read(raw) is None
    # an .npz whose member is a pickled object array, its SHA-256 made right
    good = checkpoint.path_for(folder, 3)
    checkpoint.write(good, {"format": checkpoint.FORMAT, "x": np.arange(3)})
    with np.load(good, allow_pickle=False) as z:
        members = {k: z[k] for k in z.files}
    members["x"] = np.array([Payload()], dtype=object)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, arr in members.items():
            with zf.open(name + ".npy", "w") as fh:
                np.lib.format.write_array(fh, arr, allow_pickle=True)
        zf.comment = b"0" * 64
    data = bytearray(buf.getvalue())
    data[-64:] = hashlib.sha256(bytes(data[:-64])).hexdigest().encode()
    obj = checkpoint.path_for(folder, 4)
    obj.write_bytes(bytes(data))
    assert checkpoint.read(obj) is None
    path, _, skipped = checkpoint.latest(folder)
    assert path == good and skipped == [obj]
    assert not marker.exists()
    # format 1: only the magic is looked at; --resume refuses with the fix
    for p in checkpoint.checkpoints(folder):
        p.unlink()
    import struct
    old = folder / legacy_checkpoint_name(5)
    old.write_bytes(b"TCCKPT01" + struct.pack("<Q", len(blob)) + bytes(32) + blob)
    from taichi_cast.run.runner import run_case
    RunFolder(tmp_path / "run").manifest_path.write_text("{}")
    import re
    with pytest.raises(TaichiCastError,
                       match=re.escape(legacy_checkpoint_name(5)) + ".*pickle.*--overwrite"):
        run_case(load_case(COOL), tmp_path / "run", quiet=True, render=False, resume=True)
    assert not marker.exists()


def test_the_state_walk_finds_nested_components_and_restores_them_in_place():
    """capture() finds Taichi fields and host values on nested components (dataclasses here),
    in lists of components too, skips what the case rebuilds, and the values come back through
    the file with their types (tuples, numpy scalars, int keys, NaN, bytes) onto the same
    objects."""
    from dataclasses import dataclass, field

    import taichi as ti

    from taichi_cast.setup.resolve import Resolved

    @dataclass
    class Pour:
        phase: str = "waiting"
        stopped_at: float | None = None
        shot: list = field(default_factory=list)

    @dataclass
    class Outlet:
        mass: ti.Field = None
        left: float = 0.0

    @dataclass
    class Sim:
        pour: Pour
        outlets: list
        T: ti.Field
        counts: dict
        mask: np.ndarray
        span: tuple = (1, 2.5)
        dt: np.float64 = np.float64(0.0)
        res: object = None
        log: object = print

    def build():
        s = Sim(Pour(), [Outlet(ti.field(ti.f64, shape=3)), Outlet(ti.field(ti.f64, shape=3))],
                ti.field(ti.f32, shape=(2, 2)), {1: 0, 2: 0}, np.zeros(4, bool))
        s.res = object.__new__(Resolved)
        s.back = s                                       # a cycle
        return s

    a = build()
    a.pour.phase, a.pour.stopped_at, a.pour.shot = "pouring", float("nan"), [(0.1, 2), (0.2, 3)]
    a.outlets[1].mass.from_numpy(np.array([1.0, 2.0, 3.0]))
    a.outlets[1].left = 0.25
    a.T.from_numpy(np.arange(4, dtype=np.float32).reshape(2, 2))
    a.counts = {1: 5, 2: 7}
    a.mask[2] = True
    a.span, a.dt = (3, 4.5, b"\x00\x01"), np.float64(1e-5)
    state = checkpoint.capture(a)
    assert set(state["fields"]) == {"outlets[0].mass", "outlets[1].mass", "T"}
    assert {"pour.phase", "pour.shot", "outlets[1].left", "counts", "mask", "span", "dt"} <= \
        set(state["host"])
    assert not any(k.startswith(("res", "back", "log")) for k in state["host"])

    import tempfile
    with tempfile.TemporaryDirectory() as d:
        p = checkpoint.path_for(Path(d), 1)
        checkpoint.write(p, {"format": checkpoint.FORMAT, "state": state})
        back = checkpoint.read(p)["state"]
    b = build()
    shot, mask = b.pour.shot, b.mask
    checkpoint.restore(b, back)
    assert b.pour.phase == "pouring" and np.isnan(b.pour.stopped_at)
    assert b.pour.shot == [(0.1, 2), (0.2, 3)] and type(b.pour.shot[0]) is tuple
    assert b.pour.shot is shot and b.mask is mask and mask[2]       # filled in place
    assert b.outlets[1].left == 0.25
    assert np.array_equal(b.outlets[1].mass.to_numpy(), [1.0, 2.0, 3.0])
    assert np.array_equal(b.T.to_numpy(), a.T.to_numpy())
    assert b.counts == {1: 5, 2: 7} and b.span == (3, 4.5, b"\x00\x01")
    assert type(b.dt) is np.float64 and b.dt == 1e-5
    # a state that does not fit (a field missing) is refused, nothing restored
    del back["fields"]["T"]
    c = build()
    with pytest.raises(checkpoint.CheckpointMismatch, match="T"):
        checkpoint.restore(c, back)
    assert c.pour.phase == "waiting"


def test_a_struct_field_whose_members_changed_is_refused():
    """A checkpoint of a struct field with other members than the running version's (the i32
    pad of an aligned struct, issue 15 item 3) is refused by name, nothing restored (was a
    KeyError from Taichi's from_numpy halfway through the restore)."""
    from dataclasses import dataclass

    import taichi as ti

    @dataclass
    class Sim:
        state: ti.Field
        T: ti.Field

    def build(**members):
        return Sim(ti.types.struct(x=ti.f64, **members).field(shape=2), ti.field(ti.f32, shape=2))

    old = build(rho=ti.f32)
    old.T.from_numpy(np.array([1.0, 2.0], np.float32))
    state = checkpoint.capture(old)
    new = build(rho=ti.f32, pad=ti.i32)
    with pytest.raises(checkpoint.CheckpointMismatch, match="'state' has members pad, rho, x"):
        checkpoint.restore(new, state)
    assert np.array_equal(new.T.to_numpy(), [0.0, 0.0])


# ------------------------------------------------------------------ the watchdog
def _water(tmp_path, **sph):
    from taichi_cast.case import case_from_dict
    return case_from_dict({
        "schema": 1, "name": "w", "dim": 2, "end_time": 0.05,
        "domain": {"lower": [0, 0], "upper": [0.1, 0.05]},
        "sph": {"spacing": 0.0025, **sph},
        "fluid": [{"material": "water", "lower": [0, 0], "upper": [0.03, 0.02],
                   "velocity": [4.0, 0.0]}],
        "render": {"enabled": False}})


def test_watchdog_flow_faster_than_sound(tmp_path):
    """A block thrown at 4 m/s with c = 5 m/s: stopped as faster than half the sound speed,
    with the fix named and the diagnostic frame written."""
    from taichi_cast.errors import InstabilityError
    from taichi_cast.run.runner import run_case
    out = tmp_path / "fast"
    with pytest.raises(InstabilityError, match="half the sound speed.*max_expected_speed"):
        run_case(_water(tmp_path, sound_speed=5.0), out, quiet=True)
    assert RunFolder(out).manifest()["status"] == "unstable"
    with np.load(RunFolder(out).diagnostic_path) as d:
        assert d["suspect"].sum() > 10


@pytest.mark.parametrize("condition", ["dt", "nan", "density"])
def test_watchdog_diagnoses_each_condition(condition):
    """The device counters the watchdog reads, set as a blow-up sets them: each gives its own
    diagnosis with the fix (the physical crafted cases: faster than sound above, particles
    leaving the domain and a sound speed far too low in test_bad_input.py)."""
    from taichi_cast.errors import InstabilityError
    from taichi_cast.simulation import Simulation
    sim = Simulation(_water(None, sound_speed=60.0))
    for _ in range(3):
        sim.step()
    sim.reports.check_health()                                 # a healthy start passes
    if condition == "dt":
        sim.fields.health.dt_free_min[None] = 1e-12                   # as after forces blew up
        match = "time step collapsed.*inlet overlapping walls.*sph.spacing"
    elif condition == "nan":
        sim.fields.health.nan_count[None] = 3
        match = "3 particle.*NaN.*sph.cfl"
    else:
        sim.fields.health.rho_dev[None] = 0.3
        match = "30 % away from its reference.*sph.sound_speed"
    with pytest.raises(InstabilityError, match=match):
        sim.reports.check_health()


def test_sigterm_is_caught_like_sigint():
    """SIGTERM (a batch system's stop) asks for the same orderly stop as Ctrl-C; outside a run
    the usual handlers are back."""
    from taichi_cast.run.runner import _Signals
    before = signal.getsignal(signal.SIGTERM)
    with _Signals() as sig:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)
        assert sig.received == signal.SIGTERM
    assert signal.getsignal(signal.SIGTERM) == before


def test_watchdog_melt_through_the_mould_wall():
    """A melt particle outside both the cavity and the wall of an STL mould (as after an impact
    broke through) stops the run with the diagnosis at the next frame."""
    from taichi_cast.errors import InstabilityError
    from taichi_cast.case import quick_case
    from taichi_cast.kinds import FLUID
    from taichi_cast.simulation import Simulation
    case = quick_case(load_case(HERE.parent / "moulds" / "step_plate_pour_2d.toml"))
    sim = Simulation(case)
    sim.run(end_time=0.04)                            # the pour has started: melt in the sprue
    kind = sim.fields.props.kind.to_numpy()
    i = int(np.flatnonzero(kind == FLUID)[0])
    ms = sim.mould_sample
    outside = ms.points(~(ms.cavity | ms.wall))
    # an exterior cell inside the lattice, below the cavity's top: through the wall, not out of
    # the box, nor the stream above the cup
    low = outside[outside[:, -1] < ms.points(ms.cavity)[:, -1].max() - 2 * ms.dx]
    target = low[len(low) // 2]
    x = sim.fields.state.x.to_numpy()
    x[i] = target
    sim.fields.state.x.from_numpy(x)
    with pytest.raises(InstabilityError, match="went through the mould wall.*wall_layers"):
        sim.next_frame()


def test_nan_in_the_particles_is_diagnosed_as_nan_through_run_case(tmp_path, monkeypatch):
    """A NaN put into a melt particle's velocity and density (in the fields, not the counter):
    the run stops naming NaN and that particle, not 'left the domain' (Taichi's fast-math folds
    `x != x` away, so the solver reads bit patterns); run.json says unstable."""
    from taichi_cast import Simulation, run_case
    from taichi_cast.case import load_case, quick_case
    from taichi_cast.errors import InstabilityError
    from taichi_cast.kinds import FLUID

    poisoned = {}
    begin = Simulation.begin

    def begin_then_poison(sim):
        begin(sim)
        if not poisoned:
            kind = sim.fields.props.kind.to_numpy()
            i = int(np.flatnonzero(kind == FLUID)[len(kind) // 4])
            poisoned["id"] = int(sim.fields.props.id[i])
            sim.fields.state.v[i] = [float("nan")] * sim.dim
            sim.fields.state.rho[i] = float("nan")

    monkeypatch.setattr(Simulation, "begin", begin_then_poison)
    case = quick_case(load_case(HERE.parent / "moulds" / "dambreak_2d.toml"))
    out = tmp_path / "run"
    with pytest.raises(InstabilityError) as err:
        run_case(case, out, quiet=True, render=False)
    msg = str(err.value)
    assert "NaN" in msg and "left the domain" not in msg, msg
    # the example named is a particle whose values are not finite in the diagnostic frame
    import re
    m = re.search(r"for example particle (\d+) at .* m/s; not finite: ([a-z, ]+)\)", msg)
    assert m, msg
    with np.load(RunFolder(out).diagnostic_path, allow_pickle=False) as d:
        order_id = int(m.group(1))
        assert not (np.isfinite(d["v"][order_id]).all() and np.isfinite(d["rho"][order_id]))
        assert d["suspect"][poisoned["id"]]
    assert RunFolder(out).manifest()["status"] == "unstable"


CHILD_KERNEL = """
from taichi_cast import runtime
runtime.init("cpu")
import taichi as ti
x = ti.field(ti.f32, 4)
@ti.kernel
def fill():
    for i in x:
        x[i] = i
fill()
print(x.to_numpy().sum())
"""


def test_a_lock_left_in_the_kernel_cache_by_a_killed_run_does_not_break_later_runs(tmp_path):
    """A process killed while Taichi writes its cache index leaves `ticache.lock` behind; Taichi
    itself then warns and compiles without a cache in every later process. The next run removes
    a lock older than any live process holds one, and uses the cache."""
    import os

    from taichi_cast import runtime
    cache = tmp_path / "ticache"
    cache.mkdir()
    env = {**os.environ, "TI_OFFLINE_CACHE_FILE_PATH": str(cache)}
    lock = cache / "ticache.lock"
    lock.touch()
    old = time.time() - 10 * runtime.STALE_LOCK_AGE_S
    os.utime(lock, (old, old))
    script = tmp_path / "kernel.py"       # Taichi reads a kernel's source from its file
    script.write_text(CHILD_KERNEL)
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=env,
                       timeout=120)
    assert r.returncode == 0 and r.stdout.split()[-1] == "6.0", r.stderr
    assert "removed a stale lock" in r.stderr and "Lock" not in r.stderr, r.stderr
    assert not lock.exists() and list(cache.glob("*.tic"))      # the cache was written
    # a lock younger than that may be a live process's: it is left alone
    young = cache / "llvm" / "metadata.lock"
    young.parent.mkdir()
    young.touch()
    assert runtime.clear_stale_cache_locks(cache) == [] and young.exists()
    assert runtime.clear_stale_cache_locks(
        cache, now=time.time() + 2 * runtime.STALE_LOCK_AGE_S) == [young]


def test_a_run_that_failed_before_its_first_frame_does_not_block_its_rerun(tmp_path, capsys):
    """A case whose STL is missing fails while the mould is built, after the output folder was
    made; the corrected case, run with the very same command, takes the folder."""
    from taichi_cast.cli import main
    case = tmp_path / "plate.toml"
    good = (HERE / "cases" / "tiny_feeding_plate_2d.toml").read_text().replace(
        '"../../moulds/feeding_plate.stl"', f'"{(HERE.parent / "moulds" / "feeding_plate.stl")}"')
    case.write_text(good.replace("feeding_plate.stl", "feeding_plate_typo.stl"))
    out = tmp_path / "out"
    args = ["run", str(case), "--out", str(out), "--quiet", "--no-render", "--end-time", "0.02"]
    assert main(args) == 2
    assert "feeding_plate_typo.stl" in capsys.readouterr().err
    case.write_text(good)
    assert main(args) == 0, capsys.readouterr().err
    assert RunFolder(out).manifest()["status"].startswith("completed")
