"""`fino-twin show`: the contact sheet and the movie of an episode."""

from __future__ import annotations

import imageio.v3 as iio
import numpy as np
import pytest
from test_dataset import fake_episode

from policies.cli import main
from twin.dataset import DatasetError, write_episode
from twin.export import export_failure
from twin.real_frames import comparison_frames, real_recording
from twin.show import load_episode, phase_at, show


def test_phase_at_follows_the_phase_marks():
    phases = {"approach": [0.0, 1.0], "manipulate": [1.0, 2.5], "retreat": [2.5, 3.0]}
    assert [phase_at(t, phases) for t in (0.0, 0.99, 1.0, 2.7, 3.0, 3.5)] == [
        "approach",
        "approach",
        "manipulate",
        "retreat",
        "retreat",
        "-",
    ]


def test_show_writes_a_contact_sheet_and_a_gif(tmp_path):
    ep = fake_episode("pour", 7, "spill", frames=12, size=16, onset_s=0.6)
    written = show(ep, tmp_path / "sheet.png", gif=tmp_path / "movie.gif")
    sheet = iio.imread(written["png"])
    assert sheet.ndim == 3 and sheet.shape[1] > 1000 and sheet.shape[0] > 600
    assert sheet[..., :3].std() > 20  # frames, plots and text, not a blank canvas
    movie = iio.imread(written["gif"], index=None)
    assert movie.shape[0] == len(ep.frame_t) and movie.shape[1] == 256
    assert not np.array_equal(movie[0], movie[-1])  # the time (and the frames) change
    assert len(list(tmp_path.iterdir())) == 2  # no temporary files left


def test_show_command_reads_a_data_set_folder_and_an_id(tmp_path, capsys):
    ep = fake_episode("push", 3, frames=5)
    write_episode(tmp_path / "set", ep)
    out = tmp_path / "push.png"
    assert main(["show", str(tmp_path / "set"), ep.id, "--out", str(out)]) == 0
    assert out.stat().st_size > 10_000 and capsys.readouterr().out.strip() == str(out)
    assert main(["show", str(tmp_path / "set")]) == 2
    assert "name an episode id too" in capsys.readouterr().err
    with pytest.raises(DatasetError, match="lists no episode 'nope'"):
        load_episode(tmp_path / "set", "nope")


def test_an_episode_beside_its_own_failure_export_shows_the_same_pixels(tmp_path, capsys):
    """The real-frames check on a FAILURE-layout folder: here the episode's own export, so the two rows agree."""
    ep = fake_episode("pour", 4, frames=6, size=16)
    write_episode(tmp_path / "set", ep)
    export_failure(tmp_path / "set", tmp_path / "real")
    twin_views, real_views = comparison_frames(ep, real_recording(tmp_path / "real", "pour"))
    assert len(twin_views) == len(real_views) == 4 and twin_views[0].shape == (224, 224, 3)
    for twin_view, real_view in zip(twin_views, real_views):  # the export enlarged with smoothing, the view without
        assert np.abs(twin_view.astype(int) - real_view.astype(int)).mean() < 40
    assert np.abs(twin_views[0].astype(int) - real_views[-1].astype(int)).mean() > 60  # other frames differ
    out = tmp_path / "sheet.png"
    assert main(["show", str(tmp_path / "set"), ep.id, "--out", str(out), "--real", str(tmp_path / "real")]) == 0
    assert iio.imread(tmp_path / "sheet-vs-real.png")[..., :3].std() > 20
    assert capsys.readouterr().out.split() == [str(out), str(tmp_path / "sheet-vs-real.png")]
    assert main(["show", str(tmp_path / "set"), ep.id, "--out", str(out), "--real", str(tmp_path / "set")]) == 2
    assert "has no pour recordings" in capsys.readouterr().err
    with pytest.raises(DatasetError, match="has no recording 'nope'"):
        real_recording(tmp_path / "real", "pour", "nope")
