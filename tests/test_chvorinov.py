"""Chvorinov's rule in sand (benchmarks/chvorinov.py): three instant-filled A356 squares in
silica sand solidify in times that grow as the square of their modulus. Slow: some 30 s."""
import pytest

pytestmark = pytest.mark.slow


def test_solidification_time_grows_as_the_modulus_squared(tmp_path):
    """Perfect contact (the mould alone controls the heat flow, the case Chvorinov's rule is
    for): measured slope 1.94 at 2 mm (M = 5, 7.5, 11.25 mm; t = 96, 212, 461 s). With the
    preset's 500 W/m^2/K the interface's resistance adds a term linear in M and the slope is
    1.76, as the rule's generalisation t = a M + b M^2 expects."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).parent.parent / "benchmarks"))
    import chvorinov
    res = chvorinov.main(["--out", str(tmp_path), "--interface", "perfect", "--json"])
    assert res["slope"] == pytest.approx(2.0, rel=0.10)
    for row in res["rows"]:
        assert row["status"] == "completed (all melt solid)"
        assert abs(row["imbalance"]) < 1e-6
