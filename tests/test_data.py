import warnings

import numpy as np
import pytest

from unimask.data import cmu, h36m
from unimask.data.expmap import DataError, read_expmap_file
from unimask.data.windows import cmu_test_starts, h36m_test_starts, protocol_windows, sliding_windows


def test_h36m_take_loads_at_25hz_in_metres(h36m_root):
    seq = h36m.load_sequence(h36m_root / "S5" / "walking_1.txt")
    assert seq.fps == 25.0 and seq.positions.shape == (1500, 32, 3)
    assert (seq.subject, seq.action, seq.subaction) == ("S5", "walking", 1)
    head, foot = seq.positions[:, 14], seq.positions[:, 3]
    assert 1.2 < np.median(head[:, 1] - foot[:, 1]) < 1.9  # a standing person, y up, metres
    assert np.allclose(seq.positions[:, 0], 0.0)  # benchmark frame: root at the origin


def test_h36m_world_trajectory_walks_somewhere(h36m_root):
    seq = h36m.load_sequence(h36m_root / "S5" / "walking_1.txt", frame="world")
    root = seq.positions[:, 0]
    step = np.linalg.norm(np.diff(root[:, [0, 2]], axis=0), axis=-1)
    assert 35.0 < step.sum() < 50.0  # about 41 m walked in 60 s
    assert 0.5 < np.median(step) * seq.fps < 2.0  # walking speed [m/s]
    assert np.ptp(root[:, 1]) < 0.6  # stays at about one height
    bench = h36m.load_sequence(h36m_root / "S5" / "walking_1.txt")
    # same body shape in both frames: bone lengths agree
    for p in (bench.positions, seq.positions):
        assert np.allclose(np.linalg.norm(p[:, 3] - p[:, 2], axis=-1), 0.454206447, atol=1e-6)


def test_h36m_other_phase_holds_the_frames_in_between(h36m_root):
    path = h36m_root / "S5" / "walking_1.txt"
    even, odd = (h36m.load_sequence(path, frame="world", phase=p).positions for p in (0, 1))
    assert odd.shape == even.shape  # 3000 recorded frames: 1500 in each phase
    midpoint = 0.5 * (even[:-1] + even[1:])
    step = np.linalg.norm(even[1:] - even[:-1], axis=-1).mean()
    assert np.linalg.norm(odd[:-1] - midpoint, axis=-1).mean() < 0.2 * step  # half-way along each step
    with pytest.raises(ValueError, match="phase must be in 0 .. 1, got 2"):
        h36m.load_sequence(path, phase=2)
    with pytest.warns(UserWarning):
        both = h36m.load_split(h36m_root, "test", actions=("walking",), phases=(0, 1))
    assert [s.subaction for s in both] == [1, 1]
    assert np.array_equal(both[1].positions, h36m.load_sequence(path, phase=1).positions)


def test_h36m_split_warns_about_missing_takes(h36m_root):
    with pytest.warns(UserWarning) as record:
        seqs = h36m.load_split(h36m_root, "test", actions=("walking", "greeting"))
    messages = " ".join(str(w.message) for w in record)
    assert "take S5/walking_2" in messages and "take S5/greeting_2" in messages
    assert [(s.action, s.subaction) for s in seqs] == [("walking", 1), ("greeting", 1)]


def test_cmu_take_loads(cmu_root):
    seq = cmu.load_sequence(cmu_root / "test" / "walking" / "walking_1.txt")
    assert seq.positions.shape[1:] == (38, 3) and seq.fps == 25.0
    world = cmu.load_sequence(cmu_root / "test" / "walking" / "walking_1.txt", frame="world")
    travel = np.linalg.norm(world.positions[-1, 0, [0, 2]] - world.positions[0, 0, [0, 2]])
    assert travel > 2.0  # the walker moves forward
    assert len(cmu.load_split(cmu_root, "test")) == 2


def test_protocol_windows_and_seeded_starts(h36m_root):
    s1, s2 = h36m_test_starts(1000, 1200)
    again = h36m_test_starts(1000, 1200)
    assert np.array_equal(s1, again[0]) and len(s1) == len(s2) == 128
    assert s1.min() >= 16 and s1.max() < 1000 - 150
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        seqs = h36m.load_split(h36m_root, "test", actions=("walking",))
    (walking,) = protocol_windows("h36m", seqs, 75)
    assert walking.windows.shape == (128, 75, 32, 3)
    c = cmu_test_starts(300)
    assert len(c) == 8 and c.max() < 300 - 75


def test_sliding_windows_is_a_view():
    x = np.arange(10 * 2 * 3, dtype=float).reshape(10, 2, 3)
    w = sliding_windows(x, 4, stride=2)
    assert w.shape == (4, 4, 2, 3)
    assert np.array_equal(w[1], x[2:6])


# --- bad input -------------------------------------------------------------------------------------

def write(tmp_path, text, name="walking_1.txt"):
    path = tmp_path / name
    path.write_text(text)
    return path


def good_row(n=99):
    return ",".join(["0.1"] * n)


def test_wrong_value_count_names_file_and_line(tmp_path):
    path = write(tmp_path, good_row() + "\n" + ",".join(["0.1"] * 98) + "\n")
    with pytest.raises(DataError, match=r"walking_1.txt:2: 98 values; expected 99"):
        read_expmap_file(path, 99)


def test_non_numeric_and_nan_fields(tmp_path):
    path = write(tmp_path, good_row() + "\n" + good_row() + "\n" + "abc," + good_row(98) + "\n")
    with pytest.raises(DataError, match=r":3: value 1 is not a number"):
        read_expmap_file(path, 99)
    path = write(tmp_path, good_row() + "\n" + "0.1,nan," + good_row(97) + "\n")
    with pytest.raises(DataError, match=r":2: value 2 is nan"):
        read_expmap_file(path, 99)


def test_empty_and_missing_files(tmp_path):
    with pytest.raises(DataError, match="empty"):
        read_expmap_file(write(tmp_path, "\n\n"), 99)
    with pytest.raises(DataError, match="no such file"):
        read_expmap_file(tmp_path / "absent.txt", 99)


def test_trailing_comma_rows_accepted(tmp_path):
    path = write(tmp_path, good_row(117) + ",\n" + good_row(117) + ",\n")
    assert read_expmap_file(path, 117).shape == (2, 117)


def test_folder_with_no_recognised_files(tmp_path):
    (tmp_path / "S5").mkdir()
    (tmp_path / "S5" / "notes.txt").write_text("hello")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(DataError, match="no Human3.6M files"):
            h36m.load_split(tmp_path, "test")
        with pytest.raises(DataError, match="no such folder"):
            h36m.load_split(tmp_path / "nope", "test")
    with pytest.raises(DataError, match="no such folder"):
        cmu.load_split(tmp_path, "test")
    with pytest.raises(ValueError, match="walking"):
        h36m.load_split(tmp_path, "test", actions=("dancing",))
