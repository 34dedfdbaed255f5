import json
import os
from pathlib import Path

import pytest

from platoonctl.experiments.executor import ExecOptions, Task, run_tasks

FN = "_tasks:noisy_sum"


@pytest.fixture(autouse=True)
def _task_path(monkeypatch):
    # spawned workers and Ray workers find tests/experiments/_tasks.py through PYTHONPATH
    here = str(Path(__file__).parent)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([here, os.environ.get("PYTHONPATH", "")]))


def _tasks(n, log=None, seed=7):
    return [Task(FN, {"seed": seed, "i": i, **({"log": str(log)} if log else {})}) for i in range(n)]


def _quiet(workers=1, ray=None):
    return ExecOptions(workers=workers, ray_address=ray, progress=False)


def test_cache_second_run_does_zero_work(tmp_path):
    log = tmp_path / "calls.log"
    r1 = run_tasks(_tasks(5, log), tmp_path / "cache", _quiet())
    assert (r1.n_cached, r1.n_computed) == (0, 5)
    assert len(log.read_text().splitlines()) == 5
    r2 = run_tasks(_tasks(5, log), tmp_path / "cache", _quiet())
    assert (r2.n_cached, r2.n_computed) == (5, 0)
    assert len(log.read_text().splitlines()) == 5  # no task ran again
    assert [r["value"] for r in r1.results] == [r["value"] for r in r2.results]
    files = sorted((tmp_path / "cache").glob("*.json"))
    assert len(files) == 5 and not list((tmp_path / "cache").glob(".*tmp"))
    rec = json.loads(files[0].read_text())
    assert rec["fn"] == FN and "result" in rec


def test_new_config_runs_only_the_new_task(tmp_path):
    log = tmp_path / "calls.log"
    run_tasks(_tasks(3, log), tmp_path / "cache", _quiet())
    rep = run_tasks(_tasks(4, log), tmp_path / "cache", _quiet())
    assert (rep.n_cached, rep.n_computed) == (3, 1)
    assert log.read_text().splitlines()[-1].split()[0] == "3"


def test_interrupt_keeps_finished_tasks(tmp_path):
    log = tmp_path / "calls.log"
    tasks = [Task("_tasks:fail_on", {"i": i, "bad": 3, "log": str(log)}) for i in range(6)]
    with pytest.raises(KeyboardInterrupt):
        run_tasks(tasks, tmp_path / "cache", _quiet())
    assert len(list((tmp_path / "cache").glob("*.json"))) == 3  # tasks 0, 1, 2 survived
    ok = [Task("_tasks:fail_on", {"i": i, "bad": 3, "log": str(log)}) for i in range(3)]
    assert run_tasks(ok, tmp_path / "cache", _quiet()).n_computed == 0


def test_corrupt_cache_file_is_recomputed(tmp_path):
    t = _tasks(1)
    run_tasks(t, tmp_path / "cache", _quiet())
    (f,) = (tmp_path / "cache").glob("*.json")
    f.write_text("{not json")
    rep = run_tasks(t, tmp_path / "cache", _quiet())
    assert rep.n_computed == 1


def test_local_pool_equals_serial(tmp_path):
    serial = run_tasks(_tasks(6), None, _quiet(workers=1))
    pool = run_tasks(_tasks(6), tmp_path / "c", _quiet(workers=2))
    assert [r["value"] for r in pool.results] == [r["value"] for r in serial.results]
    assert [r["i"] for r in pool.results] == list(range(6))  # task order, not finish order
    assert all(r["pid"] != os.getpid() for r in pool.results)  # really in workers


def test_bad_task_spec():
    with pytest.raises(ValueError, match="fn"):
        Task("no_colon", {})
    with pytest.raises(ValueError, match="config"):
        Task("a:b", {"x": object()})
    with pytest.raises(ValueError, match="workers"):
        ExecOptions(workers=0)


def test_ray_local_instance(tmp_path):
    ray = pytest.importorskip("ray")
    here = str(Path(__file__).parent)
    src = str(Path(__file__).parents[2])
    ray.init(
        num_cpus=2, include_dashboard=False, log_to_driver=False,
        runtime_env={"env_vars": {"PYTHONPATH": os.pathsep.join([here, src])}},
    )
    try:
        rep = run_tasks(_tasks(4), tmp_path / "cache", _quiet(ray="local"))
        assert ray.is_initialized()  # an instance we did not start is left running
    finally:
        ray.shutdown()
    serial = run_tasks(_tasks(4), None, _quiet())
    assert [r["value"] for r in rep.results] == [r["value"] for r in serial.results]
    assert rep.n_computed == 4
    again = run_tasks(_tasks(4), tmp_path / "cache", _quiet(ray="local"))
    assert again.n_computed == 0  # resumed from the cache without even starting Ray


@pytest.mark.parametrize("address", ["127.0.0.1:1", "ray://127.0.0.1:1"])
def test_unreachable_ray_address_is_one_line_exit_2(tmp_path, capsys, address):
    pytest.importorskip("ray")
    from platoonctl.cli import main

    rc = main(["experiment", "generalization", "--trials", "4", "--chunk", "4", "--n", "20",
               "--policies", "ps2", "--out", str(tmp_path), "--ray", address, "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "ray: cannot reach" in err[0] and address in err[0]
    assert not list((tmp_path / "cache").glob("*.json"))


def test_ray_address_parsing():
    from platoonctl.experiments.executor import _split_address

    assert _split_address("ray://head:10001") == ("head", 10001)
    assert _split_address("10.0.0.2:6379") == ("10.0.0.2", 6379)
    assert _split_address("auto") is None
