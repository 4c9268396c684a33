"""The package keeps the shape of its pipeline (docs/layout.md): case -> setup -> solver ->
analysis -> run/post -> cli. Read from the source with ast, nothing imported."""
import ast
import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "taichi_cast"


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path, top_level_only: bool) -> set[str]:
    """The taichi_cast modules `path` imports (relative imports resolved)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    out = set()
    for node in nodes:
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.startswith("taichi_cast"):
                out.add(mod)
                # `from . import x` names submodules
                for alias in node.names:
                    if (PACKAGE.parent / (mod.replace(".", "/") + f"/{alias.name}.py")).exists():
                        out.add(f"{mod}.{alias.name}")
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("taichi_cast"))
    return out


MODULES = {_module_name(p): p for p in PACKAGE.rglob("*.py")}


def _within(module: str, packages) -> bool:
    """module is one of packages or inside one (taichi_cast.runtime is not in taichi_cast.run)."""
    return any(module == p or module.startswith(p + ".") for p in packages)


def test_solver_imports_no_later_stage():
    later = ("taichi_cast.analysis", "taichi_cast.run", "taichi_cast.post",
             "taichi_cast.simulation", "taichi_cast.cli",
             "taichi_cast.viewer")
    bad = {name: sorted(m for m in _imports(path, top_level_only=False) if _within(m, later))
           for name, path in MODULES.items() if name.startswith("taichi_cast.solver")}
    assert not {k: v for k, v in bad.items() if v}, bad


def test_earlier_stages_import_no_later_one():
    """case and setup know nothing of the monitors or the run; the monitors (analysis) never
    reach back into the simulation, the runner or the pictures."""
    after_analysis = ("taichi_cast.run", "taichi_cast.post", "taichi_cast.simulation",
                      "taichi_cast.cli", "taichi_cast.viewer")
    rules = {"taichi_cast.case": after_analysis + ("taichi_cast.analysis", "taichi_cast.setup",
                                                   "taichi_cast.solver"),
             # the set-up reads no solver: what both need (the memory formula) is on the ground
             # floor (taichi_cast/memory.py)
             "taichi_cast.setup": after_analysis + ("taichi_cast.analysis", "taichi_cast.solver"),
             "taichi_cast.analysis": after_analysis + ("taichi_cast.solver",)}
    bad = {}
    for name, path in MODULES.items():
        for stage, forbidden in rules.items():
            if name == stage or name.startswith(stage + "."):
                hits = [m for m in _imports(path, False) if _within(m, forbidden)]
                if hits:
                    bad[name] = hits
    assert not bad, bad


def test_no_import_loop_at_module_level():
    graph = {}
    for name, path in MODULES.items():
        deps = set()
        for m in _imports(path, top_level_only=True):
            # importing a.b.c runs a and a.b first; only modules of the package count
            while m and m not in MODULES:
                m = m.rpartition(".")[0]
            if m and m != name:
                deps.add(m)
        graph[name] = deps
    # packages' __init__ re-exports are expected edges (a package imports its own modules)
    seen, stack, cycles = set(), [], []

    def visit(node):
        if node in stack:
            cycle = stack[stack.index(node):] + [node]
            if not all(a.startswith(b + ".") or b.startswith(a + ".")
                       for a, b in zip(cycle, cycle[1:])):
                cycles.append(cycle)
            return
        if node in seen:
            return
        seen.add(node)
        stack.append(node)
        for d in sorted(graph.get(node, ())):
            visit(d)
        stack.pop()

    for n in sorted(graph):
        visit(n)
    assert not cycles, cycles


def test_no_module_over_650_lines():
    long = {name: n for name, p in MODULES.items()
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > 650}
    assert not long, f"split these modules by responsibility: {long}"


def test_no_module_reaches_up_into_the_package_root():
    """The package's __init__ re-exports the upper layers (Simulation, run_case, sweep); a module
    taking a name from it (once: the runner's version) has an arrow up. Submodules of the root
    (runtime, errors, kinds, version, memory: the ground floor) are fine. The version lives on
    the ground floor, taichi_cast/version.py."""
    bad = {}
    for name, path in MODULES.items():
        if name == "taichi_cast":
            continue
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.level and not node.module:
                base = package.split(".")
                if base[:len(base) - node.level + 1] == ["taichi_cast"]:
                    names = [a.name for a in node.names
                             if not (PACKAGE / f"{a.name}.py").exists()
                             and not (PACKAGE / a.name / "__init__.py").exists()]
                    if names:
                        bad[name] = names
    assert not bad, bad


# ------------------------------------------------------------------ the run folder's names
# post/folder.py (RunFolder) is the one place that spells a run folder's file and folder names
# (issue 29); everyone else asks it. A string is a spelling when it is such a name, a glob or a
# numbered name (frame_*.npz, checkpoint_00003.npz, png_<mode>), or a piece of a path that holds
# one; the bare folder words (frames, checkpoints) only where they make a path, since they are
# also the keys of run.json and of the folder's sizes. Docstrings, dict keys and subscripts
# (manifest["frames"]) are not looked at.
TESTS = Path(__file__).resolve().parent
_FILE_NAME = re.compile(
    r"run\.json|summary\.json|case\.resolved\.toml|fill_map\.npz|diagnostic\.(npz|png)"
    r"|variant\.(toml|json)|run\.log|casting_surface\.vtk|history\.png|result_\w+\.png"
    r"|(frame|checkpoint)_(\d|\*|N|\Z)\S*|png_\S*")
_FOLDER = re.compile(r"frames|checkpoints|paraview|surface")
# in any text, messages too: a numbered file or a glob of them ("holds no frame_*.npz")
_NUMBERED = re.compile(r"\b(frame|checkpoint)_(\d|\*|N{3})|\bpng_\*")
_PATH_CALLS = {"Path", "PurePath", "joinpath", "join", "glob", "rglob", "iglob"}
NAME_SPELLERS = {
    PACKAGE / "post" / "folder.py",         # the contract itself
    TESTS / "test_layout.py",               # this test, which names the patterns it looks for
}
# the case's help texts (case/models.py, mirrored in docs/case-reference.md) tell people what a
# [render] png choice writes; case/ may not import post/ (the rule above), so they keep prose
# like "frame_00000.png ..." (the names themselves are still checked there)
PROSE_EXEMPT = (PACKAGE / "case",)


def _name_spellings(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip, path_parts = set(), set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            first = node.body[0] if node.body else None
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                skip.add(id(first.value))
        elif isinstance(node, ast.Dict):
            skip.update(id(k) for k in node.keys if k is not None)
        elif isinstance(node, ast.Subscript):
            skip.add(id(node.slice))
        elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div):
            path_parts.update((id(node.left), id(node.right)))
        elif isinstance(node, ast.Call):
            f = node.func
            if (f.id if isinstance(f, ast.Name) else getattr(f, "attr", None)) in _PATH_CALLS:
                path_parts.update(id(a) for a in node.args)
    prose = not any(path.is_relative_to(p) for p in PROSE_EXEMPT)
    found = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Constant) and isinstance(node.value, str)) \
                or id(node) in skip:
            continue
        s = node.value
        # a path's pieces ("paraview/melt.pvd", f"{out}/frames/"), never prose
        parts = s.split("/") if "/" in s and not any(c.isspace() for c in s) else [s]
        hit = (any(_FILE_NAME.fullmatch(p) for p in parts)
               or (_FOLDER.fullmatch(s) and id(node) in path_parts)
               or (len(parts) > 1 and any(_FOLDER.fullmatch(p) for p in parts))
               or (prose and _NUMBERED.search(s)))
        if hit:
            found.append((node.lineno, f"{path.relative_to(PACKAGE.parent)}:{node.lineno}: "
                                       f"{s[:60]!r}"))
    return [text for _, text in sorted(found)]


def test_only_the_run_folder_spells_its_names():
    """Every file and folder name of a run folder (frames/frame_00012.npz, run.json, summary.json,
    case.resolved.toml, checkpoints/checkpoint_*.npz, png_<mode>/ ...) is spelt in
    taichi_cast/post/folder.py alone: the package and the tests ask RunFolder (frame_path,
    frames(), manifest(), checkpoints_dir, checkpoint_path, png_dir ...) or its constants."""
    files = sorted(set(PACKAGE.rglob("*.py")) | set(TESTS.glob("*.py")))
    found = [hit for p in files if p not in NAME_SPELLERS for hit in _name_spellings(p)]
    assert not found, "spelt outside post/folder.py (ask RunFolder):\n" + "\n".join(found)
