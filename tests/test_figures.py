"""nnod_planner.evaluation.figures: both PNGs from a short race and a tiny synthetic bag."""
import numpy as np

DT_NS = 100_000_000  # 10 Hz, as nnod-collect records


def write_synthetic_bag(path, seconds: float = 2.5):
    """/race/state of two cars driving the default track's racing line at constant speed, the
    ego 12 m behind the rival (the layout nnod-collect writes: RaceState wrappers, car-major)."""
    import jax.numpy as jnp

    from nnod_msgs_py.bag import BagWriter
    from nnod_msgs_py.topics import TOPICS, topic_name
    from nnod_msgs_py.wrappers import RaceState
    from race_sim import track as trk

    track = trk.load_track("default")
    t = np.arange(int(round(seconds / 0.1)) + 1) * 0.1
    v = np.array([15.0, 13.0])
    s0 = np.array([100.0, 112.0])
    s = np.mod(s0[None] + v[None] * t[:, None], float(track.length))  # [M, 2]
    tp = trk.lookup(track, jnp.asarray(s))
    xy = np.asarray(trk.to_xy(track, jnp.asarray(s), tp.e_race))
    q = np.concatenate([xy, np.asarray(tp.heading)[..., None], np.broadcast_to(v, s.shape)[..., None]], -1)
    topic, ros_type = topic_name("race_state"), TOPICS["race_state"].ros_type
    with BagWriter(path, overwrite=True) as w:
        for k in range(len(t)):
            st = RaceState(k * DT_NS, ("ego", "rival"), q[k], s[k], np.asarray(tp.e_race)[k],
                           v * t[k], np.zeros(2))
            w.write(topic, ros_type, st.to_msg(), k * DT_NS)
    return path


def test_figures_main_writes_both_pngs(tmp_path):
    from nnod_planner.evaluation.figures import main

    bag = write_synthetic_bag(tmp_path / "tiny.mcap")
    out = tmp_path / "figs"
    assert main(["--out-dir", str(out), "--duration", "2", "--bag", str(bag)]) == 0
    for name in ("fig2_snapshots.png", "fig4_replay.png"):
        png = out / name
        assert png.is_file(), name
        assert png.stat().st_size > 10_000, (name, png.stat().st_size)


def test_missing_bag_still_makes_fig2_and_returns_2(tmp_path, capsys, monkeypatch):
    """No bag: a clear error naming the folder and how to make it, exit 2, fig 2 still made
    (the race is short: 0.3 s, and the jitted steps are in the compilation cache by now)."""
    from nnod_planner.evaluation import figures

    monkeypatch.setattr(figures, "EXPERT_DIR", tmp_path / "no_bags")
    rc = figures.main(["--out-dir", str(tmp_path), "--duration", "0.3"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "no_bags" in err and "nnod-collect" in err and "make models" in err
    assert (tmp_path / "fig2_snapshots.png").is_file()
    assert not (tmp_path / "fig4_replay.png").exists()
