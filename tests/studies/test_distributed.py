"""Dask execution: a real LocalCluster of worker processes gives the rows of the in-process
runner bit for bit, and a worker killed in the middle of a sweep loses nothing."""

from __future__ import annotations

import os
import signal
import sys

import numpy as np
import pytest

from tdcontrol import cli
from tdcontrol.errors import MissingDependency, ParameterError
from tdcontrol.studies import distributed, runner, sweep

pytestmark = pytest.mark.scale

dask_distributed = pytest.importorskip("distributed")


def bits(table):
    out = {}
    for name in table.column_names:
        values = table.column(name).to_pylist()
        if values and isinstance(values[0], float):
            out[name] = np.array(values, dtype=np.float64).view(np.uint64).tolist()
        else:
            out[name] = values
    return out


def row_bits(rows):
    """Rows with every float as its IEEE bit pattern (NaN compares equal to itself)."""
    return [{k: (np.float64(x).view(np.uint64).item() if isinstance(x, float) else x)
             for k, x in row.items()} for row in rows]


def spec_of(runs_per_point: int, chunk_size: int, duration: float = 0.2):
    return sweep.SweepSpec.from_dict({
        "sweep": {"name": "dask", "chunk_size": chunk_size},
        "fixed": {"duration": duration},
        "grid": {"eta": [2.0, 20.0, 200.0], "rho1": [1.0, 4.0]},
        "monte_carlo": {"runs": runs_per_point, "seed": 5},
    })


@pytest.fixture(scope="module")
def client():
    cluster = dask_distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                            dashboard_address=":0", silence_logs=50)
    with dask_distributed.Client(cluster) as c:
        yield c
    cluster.close()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The sweep of the cluster tests, run in this process."""
    out = tmp_path_factory.mktemp("here")
    spec = spec_of(20, 6)
    sweep.run_sweep(spec, out)
    return spec, sweep.read_results(out)


def test_sweep_on_the_cluster_gives_the_same_bits(client, reference, tmp_path):
    spec, here = reference
    report = sweep.run_sweep(spec, tmp_path, client=client)
    assert report.runs_run == spec.n_runs == 120
    there = sweep.read_results(tmp_path)
    assert bits(there) == bits(here)


def test_worker_killed_mid_sweep_loses_and_duplicates_nothing(client, reference, tmp_path):
    spec, here = reference
    pids = client.run(os.getpid)
    assert len(pids) == 2
    killed = []

    def kill_a_worker(chunk, rows):
        if not killed:
            # Both workers are busy (tasks are queued ahead); SIGKILL one of them.
            victim = sorted(pids.values())[0]
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)

    report = sweep.run_sweep(spec, tmp_path, client=client, on_chunk=kill_a_worker)
    assert killed
    assert report.runs_run == spec.n_runs
    there = sweep.read_results(tmp_path)
    assert there.column("run").to_pylist() == list(range(spec.n_runs))
    assert bits(there) == bits(here)
    assert killed[0] not in client.run(os.getpid).values()


def test_run_specs_on_the_cluster_keeps_the_order(client):
    specs = spec_of(3, 10).runs(0, 18)
    here = sweep.run_specs(specs)
    there = sweep.run_specs(specs, client=client, chunk_size=4)
    assert [r["run"] for r in there] == list(range(18))
    assert row_bits(there) == row_bits(here)


def test_map_chunks_yields_every_key_once(client):
    tasks = [(f"chunk-{i}", [{"case": 1, "controller": "tdc", "seed": 0,
                               "overrides": {"duration": 0.02, "kp": 10.0 + i}}])
             for i in range(9)]
    got = list(distributed.map_chunks(runner.run_chunk, tasks, client=client, max_pending=3))
    assert sorted(k for k, _ in got) == sorted(k for k, _ in tasks)
    for key, rows in got:
        assert rows[0]["kp"] == 10.0 + int(key.split("-")[1])


def test_local_cluster_from_the_command_line(tmp_path, reference, capsys):
    spec_file = tmp_path / "s.toml"
    spec_file.write_text('[sweep]\nname = "cli"\nchunk_size = 4\n[fixed]\nduration = 0.1\n'
                         '[grid]\nrho1 = [1.0, 2.0, 4.0]\n[monte_carlo]\nruns = 4\n')
    assert cli.main(["sweep", str(spec_file), "--out", str(tmp_path / "d"), "--dask-local", "2",
                       "--no-plots", "--no-progress"]) == 0
    assert "ran 12 runs" in capsys.readouterr().out
    sweep.run_sweep(sweep.load_spec(spec_file), tmp_path / "h")
    assert bits(sweep.read_results(tmp_path / "d")) == bits(sweep.read_results(tmp_path / "h"))


def test_in_process_needs_no_dask(monkeypatch, tmp_path):
    for name in ("dask", "distributed", "dask.distributed"):
        monkeypatch.setitem(sys.modules, name, None)
    got = list(distributed.map_chunks(len, [("a", [1, 2]), ("b", [3])]))
    assert got == [("a", 2), ("b", 1)]
    report = sweep.run_sweep(spec_of(1, 3, duration=0.05), tmp_path)
    assert report.runs_run == 6
    with pytest.raises(MissingDependency) as info:
        list(distributed.map_chunks(len, [("a", [1])], n_workers=2))
    assert "pip install 'tdcontrol[scale]'" in str(info.value)


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:8786", "tls://scheduler.lan:443",
                                     "tcp://[::1]:9000"])
def test_scheduler_addresses_accepted(address):
    assert distributed.check_scheduler(address) == address


@pytest.mark.parametrize("address", ["127.0.0.1:8786", "tcp://host", "tcp://host:0",
                                     "http://host:80", 8786])
def test_scheduler_addresses_rejected(address):
    with pytest.raises(ParameterError) as info:
        distributed.check_scheduler(address)
    assert str(info.value).startswith(
        "map_chunks.scheduler must be an address such as 'tcp://HOST:PORT', got ")


def test_one_execution_target_at_most():
    with pytest.raises(ParameterError) as info:
        distributed.map_chunks(len, [], scheduler="tcp://h:1", n_workers=2)
    assert str(info.value) == ("map_chunks: give at most one of scheduler, n_workers and "
                               "client, got scheduler and n_workers")
    with pytest.raises(ParameterError, match=r"map_chunks.n_workers must be an integer >= 1"):
        distributed.map_chunks(len, [], n_workers=0)


def test_sweep_through_a_scheduler_address(client, tmp_path):
    spec = spec_of(2, 4, duration=0.1)
    sweep.run_sweep(spec, tmp_path / "here")
    address = client.scheduler.address
    assert distributed.check_scheduler(address) == address
    report = sweep.run_sweep(spec, tmp_path / "there", scheduler=address)
    assert report.runs_run == 12
    assert bits(sweep.read_results(tmp_path / "there")) == bits(
        sweep.read_results(tmp_path / "here"))


def test_remark1_on_the_cluster_chooses_the_same(client):
    from tdcontrol.studies import tuning

    grids = {"M_bar": [0.05, 0.15, 2.0], "k": [1.0, 0.1], "a": [1.01, 1.2], "rho1": [1.0, 10.0],
             "rho2": [1.0, 2.0], "K_max": [1.0, 10.0], "K_min": [1.0, 0.5], "eta": [5.0],
             "Delta": [2e-3]}
    here = tuning.remark1(grids=grids, duration=3.0)
    there = tuning.remark1(grids=grids, duration=3.0, client=client)
    assert there.params == here.params
    for a, b in zip(here.steps, there.steps, strict=True):
        assert row_bits(a.rows) == row_bits(b.rows)


def test_optuna_trials_in_parallel_on_the_cluster(client, tmp_path):
    optuna = pytest.importorskip("optuna")
    from tdcontrol.studies import tuning

    res = tuning.optimize(1, trials=4, mc_runs=2, duration=0.2, out=tmp_path, client=client)
    assert res.n_trials == 4
    study = optuna.load_study(study_name=res.study_name, storage=res.storage)
    assert [t.state.name for t in study.trials] == ["COMPLETE"] * 4
    assert study.trials[0].params["k"] == 1.0  # the paper's point, run on a worker
    here = tuning.optimize(1, trials=1, mc_runs=2, duration=0.2, out=tmp_path / "here")
    assert here.start == res.start
