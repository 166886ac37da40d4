"""Car-following conflicts measured from leader pairs (``--ssm-engine following``) against
SUMO's SSM device and a hand calculation, on a road built here: a fast Krauss driver that
brakes late closes on a car standing on the lane."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from atd3_sumo.cli import main
from atd3_sumo.sumo.binaries import sumo_binary
from atd3_sumo.sumo.runner import SSMConfig

pytestmark = pytest.mark.sumo

LEADER_LENGTH_M = 5.0
ROUTES = f"""<routes>
    <vType id="late" carFollowModel="Krauss" sigma="0" tau="1" accel="3" decel="9"
           emergencyDecel="9" minGap="2.5" length="5" maxSpeed="20"/>
    <vType id="parked" length="{LEADER_LENGTH_M:g}" minGap="2.5"/>
    <route id="r" edges="a_b"/>
    <vehicle id="standing" type="parked" route="r" depart="0" departPos="400" departSpeed="0">
        <stop lane="a_b_0" endPos="405" duration="1000"/>
    </vehicle>
    <vehicle id="fast" type="late" route="r" depart="0" departPos="0" departSpeed="20"/>
</routes>"""


@pytest.fixture(scope="module")
def road(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("road")
    (d / "road.nod.xml").write_text('<nodes><node id="a" x="0" y="0"/>'
                                    '<node id="b" x="1000" y="0"/></nodes>')
    (d / "road.edg.xml").write_text('<edges><edge id="a_b" from="a" to="b" numLanes="1" '
                                    'speed="30"/></edges>')
    (d / "road.rou.xml").write_text(ROUTES)
    subprocess.run([sumo_binary("netconvert"), "-n", "road.nod.xml", "-e", "road.edg.xml",
                    "-o", "road.net.xml"], cwd=d, check=True, capture_output=True)
    cfg = d / "road.sumocfg"
    cfg.write_text("""<configuration>
    <input><net-file value="road.net.xml"/><route-files value="road.rou.xml"/></input>
    <time><begin value="0"/><end value="40"/><step-length value="0.1"/></time>
    <processing><collision.mingap-factor value="0"/></processing>
    <output><precision value="6"/></output>
</configuration>""")
    return cfg


def _run(cfg: Path, out: Path, engine: str, policy_path) -> tuple[dict, pd.DataFrame]:
    assert main(["run", str(cfg), "--share", "0", "--policy", str(policy_path),
                 "--ssm-engine", engine, "--out", str(out), "--no-progress"]) == 0
    return (json.loads((out / "summary.json").read_text()),
            pd.read_csv(out / "ssm_conflicts.csv"))


def test_following_conflict_matches_sumo_and_the_hand_calculation(road, tmp_path,
                                                                  policy_path):
    summary, conflicts = _run(road, tmp_path / "following", "following", policy_path)
    sumo_summary, sumo_conflicts = _run(road, tmp_path / "sumo", "sumo", policy_path)
    assert summary["ssm"]["engine"] == "following" and sumo_summary["ssm"]["engine"] == "sumo"
    assert not (tmp_path / "following" / "ssm.xml").exists()  # SUMO's device was off
    assert len(conflicts) == len(sumo_conflicts) == 1
    c = conflicts.iloc[0]
    assert (c.vehicle_a, c.vehicle_b) == ("fast", "standing") and np.isnan(c.pet_s)
    # the same minimum TTC as SUMO's device
    assert c.min_ttc_s == pytest.approx(sumo_conflicts.iloc[0].min_ttc_s, abs=1e-6)
    # and as the FCD gives it: bumper gap / closing speed, smallest over the approach
    fcd = pd.read_parquet(tmp_path / "following" / "fcd.parquet")
    wide = fcd.pivot(index="timestep_time", columns="vehicle_id",
                     values=["vehicle_pos", "vehicle_speed"]).dropna()
    gap = wide["vehicle_pos"]["standing"] - LEADER_LENGTH_M - wide["vehicle_pos"]["fast"]
    closing = wide["vehicle_speed"]["fast"] - wide["vehicle_speed"]["standing"]
    ttc = (gap / closing)[(closing > 0) & (gap <= SSMConfig().range_m)]
    assert c.min_ttc_s == pytest.approx(ttc.min(), rel=1e-4)
    assert c.min_ttc_s < 3.0 and c.max_drac_mps2 == pytest.approx(
        (closing**2 / (2 * gap))[ttc.index].max(), rel=1e-4)
    # the encounter: from the first step within range to the end of the run (the fast car
    # stays behind the standing one)
    assert c.begin_s == pytest.approx(ttc.index.min(), abs=0.05)
    assert c.end_s == pytest.approx(fcd["timestep_time"].max(), abs=0.05)
    # PET is not measured from leader pairs: null, not zero
    assert summary["ssm"]["conflicts_by_pet"] is None
    assert summary["ssm"]["ssam"]["pet_at_most_5s_conflicts"] is None
    assert sumo_summary["ssm"]["conflicts_by_pet"] == 0


def test_bad_ssm_engine_is_refused(capsys):
    with pytest.raises(ValueError, match="SSM engine 'x'"):
        SSMConfig(engine="x")
    with pytest.raises(SystemExit):
        main(["run", "ring", "--ssm-engine", "x"])
    assert "invalid choice: 'x'" in capsys.readouterr().err
