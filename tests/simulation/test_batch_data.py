"""BatchResult as data: the varied inputs as columns, to_pandas (a row per run), and save/load
with the checks of Result.save/Result.load."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

import tdcontrol as tc
from tdcontrol.cases import paper
from tdcontrol.errors import ParameterError, ParameterTypeError, ResultFileError
from tdcontrol.simulation.batch import METRICS, BatchResult, simulate_batch

DURATION = 0.3


@pytest.fixture(scope="module")
def batch():
    arms = [paper.arm(m2=m) for m in (0.8, 1.0, 1.2)]
    ctrls = [paper.controller("antsm", eta=e) for e in (10.0, 20.0, 30.0)]
    dists = [tc.SineDisturbance(a, 0.5) for a in (1.0, 2.0, [3.0, 0.5])]
    return simulate_batch(arms, ctrls, paper.trajectory(1), duration=DURATION,
                          disturbance=dists, seed=[1, 2, 3], windows={"late": (0.1, 0.3)},
                          series=["q", "tau"])


def test_the_varied_inputs_are_columns_and_the_shared_ones_are_not(batch):
    assert list(batch.params) == ["seed", "m2", "eta", "disturbance_amplitude"]
    np.testing.assert_array_equal(batch["m2"], [0.8, 1.0, 1.2])
    np.testing.assert_array_equal(batch["eta"], [[10, 10], [20, 20], [30, 30]])  # per joint
    # a scalar amplitude beside a per-joint one: that value on every joint
    np.testing.assert_array_equal(batch["disturbance_amplitude"], [[1, 1], [2, 2], [3, 0.5]])
    np.testing.assert_array_equal(batch["seed"], [1, 2, 3])
    assert not batch["m2"].flags.writeable


def test_one_shared_plant_and_controller_give_only_the_seed():
    b = simulate_batch(paper.arm(), paper.controller("antsm"), paper.trajectory(1),
                       duration=0.05, seed=[1, 2])
    assert list(b.params) == ["seed"]


def test_varied_initial_states_are_columns():
    b = simulate_batch(paper.arm(), paper.controller("antsm"), paper.trajectory(1),
                       duration=0.05, q0=[[0.0, 0.0], [0.01, 0.0]])
    np.testing.assert_array_equal(b["q0"], [[0.0, 0.0], [0.01, 0.0]])


def test_to_pandas_has_a_row_per_run_with_the_table_and_units(batch):
    pd = pytest.importorskip("pandas")
    df = batch.to_pandas()
    assert isinstance(df, pd.DataFrame) and df.index.name == "run" and len(df) == 3
    assert list(df.columns[:6]) == ["seed", "m2", "eta_j1", "eta_j2", "disturbance_amplitude_j1",
                                    "disturbance_amplitude_j2"]
    for name, col in batch.table().items():
        np.testing.assert_array_equal(df[name].to_numpy(), col)
    assert list(df["message"]) == ["", "", ""]
    np.testing.assert_array_equal(df["rmse_late_j2"], batch.windows["late"][:, 1])
    assert df.attrs["units"]["rmse"] == "rad" and df.attrs["units"]["rms_torque"] == "N m"
    assert df.attrs["units"]["rmse_late"] == "rad"


def test_save_and_load_round_trip(batch, tmp_path):
    path = batch.save(tmp_path / "sweep")
    assert path == tmp_path / "sweep.npz"
    back = BatchResult.load(path)
    for name in (*METRICS, "t", "reference", "status", "n_samples"):
        np.testing.assert_array_equal(getattr(back, name), getattr(batch, name))
    assert back.message == batch.message and back.settings == batch.settings
    assert list(back.params) == list(batch.params) and list(back.series) == ["q", "tau"]
    for name in batch.params:
        np.testing.assert_array_equal(back[name], batch[name])
        assert back[name].dtype == batch[name].dtype
    np.testing.assert_array_equal(back.series["tau"], batch.series["tau"])
    np.testing.assert_array_equal(back.windows["late"], batch.windows["late"])
    assert back.wall_time == batch.wall_time
    assert repr(back).splitlines()[1:] == repr(batch).splitlines()[1:]


def _members(path):
    with np.load(path) as data:
        return {name: np.array(data[name]) for name in data.files}


def _meta(arrays, **changes):
    meta = json.loads(str(arrays["meta"]))
    for key, value in changes.items():
        if value is KeyError:
            del meta[key]
        else:
            meta[key] = value
    arrays["meta"] = np.array(json.dumps(meta))
    return arrays


def _load_error(path):
    with pytest.raises(ResultFileError) as info:
        BatchResult.load(path)
    prefix = f"BatchResult.load: {path} is not a readable tdcontrol batch file: "
    assert str(info.value).startswith(prefix), str(info.value)
    return str(info.value)[len(prefix):]


@pytest.mark.parametrize("change, message", [
    (lambda a: _meta(a, format="tdcontrol.Result"),
     "meta 'format' is 'tdcontrol.Result', expected 'tdcontrol.BatchResult'"),
    (lambda a: _meta(a, format_version=99), "format version 99; this tdcontrol reads"),
    (lambda a: _meta(a, status=["ok", "maybe", "ok"]), "meta 'status' must be a non-empty list"),
    (lambda a: _meta(a, message=["", ""]), "meta 'message' must be a list of 3 str"),
    (lambda a: _meta(a, series=["q", "nope"]), "meta 'series' names unknown series"),
    (lambda a: _meta(a, wall_time=-1), "meta 'wall_time' must be a finite number >= 0"),
    (lambda a: _meta(a, params=KeyError), "meta has no 'params'"),
    (lambda a: {k: x for k, x in a.items() if k != "m_rmse"}, "member 'm_rmse' is missing"),
    (lambda a: {**a, "m_iae": a["m_iae"][:2]}, "member 'm_iae' must be float64 of shape (3, 2)"),
    (lambda a: {**a, "s_q": a["s_q"].astype(np.float32)}, "member 's_q' must be float64"),
    (lambda a: {**a, "n_samples": a["n_samples"] + 1000}, "'n_samples' must lie between 0"),
    (lambda a: {**a, "t": a["t"][::-1].copy()}, "series 't' must be finite and strictly"),
    (lambda a: {**a, "p_1": np.array(["a", "b", "c"])}, "member 'p_1' must be float64 or int64"),
])
def test_a_faulty_batch_file_is_named(batch, tmp_path, change, message):
    arrays = change(_members(batch.save(tmp_path / "good.npz")))
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    assert message in _load_error(bad)


def test_object_arrays_missing_files_and_non_files_are_refused(batch, tmp_path):
    arrays = _members(batch.save(tmp_path / "good.npz"))
    arrays["p_0"] = np.array([1, "x", None], dtype=object)
    bad = tmp_path / "obj.npz"
    np.savez(bad, **arrays, allow_pickle=True)
    assert "holds Python objects" in _load_error(bad)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    assert _load_error(tmp_path / "junk.npz").startswith("BadZipFile")
    with pytest.raises(ResultFileError, match="BatchResult.load: no such file"):
        BatchResult.load(tmp_path / "missing.npz")
    with pytest.raises(ResultFileError, match="is a directory, not a regular file"):
        BatchResult.load(tmp_path)
    if hasattr(os, "mkfifo"):
        os.mkfifo(tmp_path / "fifo.npz")
        with pytest.raises(ResultFileError, match="FIFO"):
            BatchResult.load(tmp_path / "fifo.npz")
    # a result file is not a batch file
    res = tc.simulate(paper.arm(), paper.controller("antsm"), paper.trajectory(1), duration=0.02)
    assert _load_error(res.save(tmp_path / "run.npz")) == (
        "meta 'format' is 'tdcontrol.Result', expected 'tdcontrol.BatchResult'")


def test_save_checks_the_path_as_result_save_does(batch, tmp_path):
    with pytest.raises(ParameterTypeError, match="BatchResult.save.path must be a str or a path"):
        batch.save(3)
    with pytest.raises(ParameterError, match="which is a directory"):
        batch.save(tmp_path)
    (tmp_path / "file").write_text("x")
    with pytest.raises(ParameterError, match="must lie in a directory"):
        batch.save(tmp_path / "file" / "b.npz")
    assert batch.save(tmp_path / "new" / "b.npz").is_file()  # parents are created
