"""``flexarm simulate --plant ... --record``, ``flexarm identify`` and ``flexarm learn`` from the
command line (in-process ``main``): bad input is one line and exit code 2; a recorded run of a
plant with no payload identifies a payload of zero (the plant's truth) within its uncertainty;
``learn`` writes a trajectory joint_trajectory_controller accepts.
"""

from __future__ import annotations

import json

import pytest
from test_jtc_rules import controller_message, execution_from_rest, validate_trajectory_msg

from flexarm_ros.cli import main
from flexarm_ros.trajectory import JointTrajectory


def _fails(argv: list[str], capsys, words: str) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err, err


def test_bad_input_is_one_line(capsys, tmp_path):
    _fails(["simulate", "--record", str(tmp_path / "r")], capsys, "--plant")
    _fails(["simulate", "--plant", "no_such_plant"], capsys, "--plant")
    _fails(["identify", str(tmp_path), "--fit", "mass"], capsys, "")
    bad = tmp_path / "plant.yaml"
    bad.write_text("flexible_links: {link3: {EI: -1}}\n")
    _fails(["simulate", "--plant", str(bad)], capsys, "flexible_links.link3.EI")


def test_record_identify_learn(capsys, tmp_path):
    run = tmp_path / "run0"
    assert main(["simulate", "--plant", "sensors_only", "--hold", "2.5", "--record", str(run)]) == 0
    assert main(["identify", str(run), "--fit", "payload,delay", "--out",
                 str(tmp_path / "id")]) == 0
    ident = json.loads((tmp_path / "id" / "identification.json").read_text())
    assert (tmp_path / "id" / "fit.png").stat().st_size > 10_000
    assert abs(ident["values"]["payload"]) < 4 * ident["sigma"]["payload"] < 0.05  # kg
    assert abs(ident["values"]["delay"]) < 4 * ident["sigma"]["delay"] < 1e-3  # s: none
    capsys.readouterr()
    # the nominal motion is no plan of the full preset (no approach): learn says so
    _fails(["learn", str(run), "--out", str(tmp_path / "l")], capsys, "approach")
    assert main(["learn", str(run), "--preset", "paper", "--out", str(tmp_path / "l")]) == 0
    # identified from the run and an excitation run (here: the same one) before learning
    assert main(["learn", str(run), "--preset", "paper", "--identify", "payload",
                 "--excitation", str(run), "--out", str(tmp_path / "li")]) == 0
    learned = json.loads((tmp_path / "li" / "learn.json").read_text())["identified"]
    assert abs(learned["values"]["payload"]) < 4 * learned["sigma"]["payload"] < 0.05  # kg
    assert main(["learn", str(run), "--preset", "paper", "--trust", "0.5", "--smooth", "4",
                 "--out", str(tmp_path / "lt")]) == 0
    trusted = json.loads((tmp_path / "lt" / "learn.json").read_text())
    assert trusted["trust_radius"] > 0 and not trusted["reverted_to_the_best_run"]
    for d in ("l", "li", "lt"):
        traj = JointTrajectory.from_csv(tmp_path / d / "trajectory.csv")
        msg = controller_message(traj, ["position"])
        assert validate_trajectory_msg(msg, list(traj.joint_names), ["position"]) is None
        assert execution_from_rest(msg) is None
