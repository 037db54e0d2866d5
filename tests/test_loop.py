import numpy as np
import pytest

from sim.cli import main
from sim.loop import STAGES, ClosedLoop, LoopConfig


@pytest.fixture(scope="module")
def records():
    loop = ClosedLoop(LoopConfig(seed=1))
    return [loop.step() for _ in range(int(loop.duration * 25))]


def test_every_stage_is_timed_and_the_arm_follows_the_hand(records):
    assert all(set(r.stage_ms) == set(STAGES) for r in records)
    hand = [np.linalg.norm(r.ee - r.truth[27]) for r in records]  # RightHand
    assert min(hand) < 0.05
    visible = np.mean([r.visible.mean() for r in records])
    assert 0.3 < visible < 0.95  # bursts and line of sight hide a share of the joints


def test_same_seed_same_loop():
    a = [ClosedLoop(LoopConfig(seed=2)).step() for _ in range(1)]
    loop_a, loop_b = ClosedLoop(LoopConfig(seed=2)), ClosedLoop(LoopConfig(seed=2))
    for _ in range(10):
        ra, rb = loop_a.step(), loop_b.step()
        assert np.array_equal(ra.visible, rb.visible) and np.allclose(ra.ee, rb.ee)
    assert a


def test_unknown_predictor_is_a_clear_error():
    with pytest.raises(FileNotFoundError, match="'clairvoyant'; expected one of zero-velocity, constant-velocity, lsq-velocity, kalman, a"):
        ClosedLoop(LoopConfig(predictor="clairvoyant"))
    with pytest.raises(ValueError, match="'oracle' is not a streaming predictor"):
        ClosedLoop(LoopConfig(predictor="oracle"))


def test_sim_cli_errors_and_human_export(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["dance"])
    assert exit_info.value.code == 2
    out = tmp_path / "human.xml"
    assert main(["human", "--out", str(out)]) == 0
    assert "<mujoco" in out.read_text()
    assert main(["bench", "--predictor", "oracle", "--steps", "1"]) == 2
    assert "not a streaming predictor" in capsys.readouterr().err  # bench times a predictor; the oracle is none
