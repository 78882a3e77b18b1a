"""Figs. 7-8 (feature tracks for single-axis moves): numbers, properties and the plotted lines."""

import numpy as np

from bvs_theory.experiments import fig07_08_feature_tracks as tracks_module
from bvs_theory.experiments.runs import RunCache, read_csv


def test_tracks_follow_properties_1_and_2():
    cfg = RunCache(None).config("sim")
    tracks = tracks_module.data(cfg)
    # P1, P2 (docs/theory/properties.md): u1 strictly increasing in X, u2 strictly decreasing in Y.
    assert np.all(np.diff(tracks["X_u1"]) > 0) and np.all(np.diff(tracks["Y_u2"]) < 0)
    dom = tracks_module.dominance(tracks)
    assert dom["X"] > 1 and dom["Y"] > 1 and dom["Z"] > 1
    # Finding: over +-60 deg, rot Z moves th1 more than its paired th2 at the simulation's start.
    assert dom["rotZ"] < 1


def test_csv_is_what_is_plotted(tmp_path):
    paths = tracks_module.main(tmp_path)
    assert [p.name for p in paths] == ["fig07_feature_tracks.png", "fig07_feature_tracks.csv",
                                       "fig08_feature_tracks.png", "fig08_feature_tracks.csv"]
    tracks = tracks_module.data(RunCache(None).config("sim"))
    for figure in (7, 8):
        csv = read_csv(tmp_path / f"fig{figure:02d}_feature_tracks.csv")
        fig = tracks_module.plot(tracks, figure)
        lines = [line for ax in fig.axes for line in ax.lines]
        assert lines
        for line in lines:
            gid = line.get_gid()
            move = gid.split("_")[0]
            column = csv[gid]
            assert np.allclose(line.get_xdata(), csv[f"{move}_offset"])
            assert np.allclose(line.get_ydata(), column - column[column.size // 2])
