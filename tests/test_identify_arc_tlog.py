"""arc-identify on a tlog of ARC's own hover (sim + onboard, lockstep): the inertia within 5 %."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from identify.cli import main

ROOT = Path(__file__).resolve().parents[1]
TRUTH = (5.6e-3, 5.6e-3, 8.9e-3)     # sim/vehicles/hummingbird.toml
MASS = 0.298


@pytest.mark.slow
def test_arc_hover_tlog_gives_the_hummingbird_inertia_and_says_the_lag_needs_a_faster_log(tmp_path, capsys):
    sys.path.insert(0, str(ROOT / "tests"))
    from test_report import record_tlog     # the onboard's --tlog of a real two-process flight

    tlog = str(tmp_path / "hover.tlog")
    work = record_tlog("hover", tlog, duration=25.0, work=tmp_path / "run")
    code = main([tlog, "--airframe", str(ROOT / "sim" / "vehicles" / "hummingbird.toml"), "--mass", str(MASS),
                 "--json"])
    out = capsys.readouterr()
    assert code == 0, out.err
    r = json.loads(out.out)
    assert r["log"]["autopilot"] == "arc" and r["log"]["rate_hz"] == pytest.approx(25.0, rel=0.01)
    if r["inertia"] is None:  # say why: the verdicts, and how the flight went
        onboard_log = Path(work, "onboard.log").read_text()[-3000:]
        main([tlog, "--airframe", str(ROOT / "sim" / "vehicles" / "hummingbird.toml"), "--mass", str(MASS)])
        pytest.fail(f"no inertia from the tlog:\n{capsys.readouterr().out}\nonboard.log (end):\n{onboard_log}")
    inertia = r["inertia"]["value"]
    for got, want in zip(inertia, TRUTH):
        assert got == pytest.approx(want, rel=0.05), r["inertia"]
    for a in r["axes"].values():
        assert a["identified"] and a["r2_holdout"] >= 0.8, r["axes"]
        # 25 Hz telemetry: a 50 ms motor is below two sample periods (80 ms)
        assert not a["lag_identified"] and "too low for the lag" in a["lag_reason"]
    # the command is ARC's torque in N m: ARC's gains (in N m) are designed, against the lag the
    # 25 Hz log could not tell (ARC_MOT_TAU left to be learnt); PX4's and ArduPilot's are not
    arc = r["suggestions"]["arc"]["params"]
    assert arc["ARC_MOT_TAU"] == -1.0 and 0.0 < arc["ARC_K"] < 1.0
    assert "N m" in r["suggestions"]["px4"]["error"] and "N m" in r["suggestions"]["ardupilot"]["error"]
