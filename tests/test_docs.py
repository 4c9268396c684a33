"""The documentation stays true to the code: docs/physics.md is the shared physics.md, the case
reference is what the models generate, and every relative link in the README and docs/ resolves."""
import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
SHARED_PHYSICS = ROOT.parent / "shared" / "physics.md"


def test_physics_md_is_the_shared_copy():
    if not SHARED_PHYSICS.exists():
        pytest.skip(f"no shared physics.md beside the repository ({SHARED_PHYSICS}) to compare with")
    assert (DOCS / "physics.md").read_bytes() == SHARED_PHYSICS.read_bytes(), (
        f"docs/physics.md differs from {SHARED_PHYSICS}: copy it again "
        f"(cp {SHARED_PHYSICS} docs/physics.md)")


def _generator():
    spec = importlib.util.spec_from_file_location("make_case_reference",
                                                  DOCS / "make_case_reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_case_reference_is_generated_from_the_models():
    text = _generator().render()
    on_disk = (DOCS / "case-reference.md").read_text(encoding="utf-8")
    assert text == on_disk, ("docs/case-reference.md is out of date with the case models: "
                             "run `python docs/make_case_reference.py`")


def test_case_reference_covers_every_table():
    from taichi_cast import Case
    text = (DOCS / "case-reference.md").read_text(encoding="utf-8")
    for name in Case.model_fields:
        field = Case.model_fields[name]
        assert f"`{field.alias or name}`" in text, name
    for heading in ("## [sph]", "## [[fluid]]", "## [mould]", "## [inlet]", "## [inlet.shot]",
                    "## [thermal]", "## [render]", "## [materials.NAME]"):
        assert heading in text


# ---------------------------------------------------------------- links
_FENCE = re.compile(r"^(```|~~~).*?^\1", re.S | re.M)
_CODE = re.compile(r"`[^`\n]*`")
_LINK = re.compile(r"\[[^\]\n]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def _anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = heading.strip().lower().replace("`", "")
    text = "".join(c for c in text if c.isalnum() or c in " -_")
    return text.replace(" ", "-")


def _anchors(md: Path) -> set:
    seen, out = {}, set()
    for line in _FENCE.sub("", md.read_text(encoding="utf-8")).splitlines():
        m = re.match(r"#{1,6}\s+(.*)", line)
        if not m:
            continue
        a = _anchor(m.group(1))
        n = seen.get(a, 0)
        out.add(a if n == 0 else f"{a}-{n}")
        seen[a] = n + 1
    return out


def _links(md: Path):
    text = _FENCE.sub("", md.read_text(encoding="utf-8"))
    for line in text.splitlines():
        yield from _LINK.findall(_CODE.sub("", line))


def _pages():
    return [ROOT / "README.md"] + sorted(DOCS.glob("*.md"))


@pytest.mark.parametrize("page", _pages(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page):
    bad = []
    for target in _links(page):
        if re.match(r"[a-z][a-z0-9+.-]*:", target):      # http:, https:, mailto:
            continue
        path, _, fragment = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            bad.append(f"{target} (no file {dest.relative_to(ROOT) if ROOT in dest.parents else dest})")
            continue
        if fragment and dest.suffix == ".md" and fragment not in _anchors(dest):
            bad.append(f"{target} (no heading #{fragment} in {dest.name})")
    assert not bad, f"{page.relative_to(ROOT)}: broken links: " + "; ".join(bad)


def _readme_commands() -> list[list[str]]:
    """Every `taichi-cast ...` command the README shows, in its code blocks and its table."""
    import re
    import shlex
    text = (ROOT / "README.md").read_text()
    found = []
    for block in re.findall(r"```bash\n(.*?)```", text, re.S):
        for line in block.splitlines():
            line = line.split("#")[0].strip()
            if line.startswith("taichi-cast "):
                found.append(shlex.split(line)[1:])
    for cell in re.findall(r"\| `(taichi-cast [^`]+)` \|\s*$", text, re.M):
        found.append(shlex.split(cell)[1:])
    return found


def test_the_readmes_commands_parse_and_name_files_that_exist():
    """The README's commands are ones the CLI takes, and the bundled files they name are there
    (the shipped cases themselves run through the CLI in tests/test_run.py)."""
    from taichi_cast.cli import build_parser
    commands = _readme_commands()
    assert len(commands) >= 10, commands
    parser = build_parser()
    for argv in commands:
        try:
            parser.parse_args(argv)
        except SystemExit:
            pytest.fail(f"the README's `taichi-cast {' '.join(argv)}` does not parse")
        for arg in argv:
            if arg.startswith("moulds/"):
                assert (ROOT / arg).exists() or argv[argv.index(arg) - 1] == "--out", arg
