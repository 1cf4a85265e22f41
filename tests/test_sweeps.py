"""Sweeps on Dask: the same rows serially, on a LocalCluster and on a cluster started by hand; a worker killed
mid-sweep; an interrupted sweep resumed; errors before any work; every sample's fate recorded."""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from moldosc.cli import main
from moldosc.config import load_preset
from moldosc.errors import ConfigError
from moldosc.sweeps import space_of, sweep
from moldosc.sweeps.cluster import RemoteCluster, batch_size

PLANT = load_preset("nucor-testbed")
#: A short run (10 summary periods and one more of 4.6 Hz need 2.4 s) keeps each sample near 50 ms.
DURATION = 3.0
GRID = ["beam.mold_mass=-20%:+20%:4", "servo.bulk_modulus=x0.5:x1.2:3"]
METRICS = ["poles", "harmonics", "resonance"]


def _sweep(tmp_path: Path | None = None, name: str = "s.parquet", **options):
    out = tmp_path / name if tmp_path is not None else None
    return sweep(PLANT, space_of(PLANT, grids=GRID), metrics=METRICS, controller="imc", duration=DURATION,
                 out=out, **options)


@pytest.fixture(scope="module")
def serial():
    return _sweep(scheduler="serial").frame()


def _same_rows(a: pd.DataFrame, b: pd.DataFrame) -> None:
    assert list(a.columns) == list(b.columns)
    assert len(a) == len(b)
    for column in a.columns:
        if a[column].dtype.kind == "f":
            assert np.array_equal(a[column].to_numpy(), b[column].to_numpy(), equal_nan=True), column
        else:
            as_lists = lambda s: [v.tolist() if isinstance(v, np.ndarray) else v for v in s]  # noqa: E731
            assert as_lists(a[column]) == as_lists(b[column]), column


def test_local_cluster_equals_serial_sample_for_sample(serial, tmp_path):
    local = _sweep(tmp_path, scheduler="local", workers=2)
    assert local.engine == "a local cluster of 2 worker processes"
    _same_rows(serial, local.frame())
    on_disk = pd.read_parquet(tmp_path / "s.parquet")
    _same_rows(serial, on_disk)
    assert not (tmp_path / "s.parquet.parts").exists()
    # Physics in the rows: a heavier mold lowers the beam's resonance.
    by_mass = serial.groupby("beam.mold_mass")["resonance_hz"].first()
    assert np.all(np.diff(by_mass.to_numpy()) < 0)
    assert set(serial["status"]) == {"ok"}


def test_the_table_carries_its_spec_and_units(tmp_path):
    result = _sweep(tmp_path, scheduler="serial")
    schema = pq.read_schema(tmp_path / "s.parquet")
    assert schema.field("beam.mold_mass").metadata[b"unit"] == b"kg"
    assert schema.field("pole_max_real").metadata[b"unit"] == b"1/s"
    assert schema.metadata[b"moldosc.sweep"].decode() == result.spec.to_json()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def hand_started_cluster(tmp_path):
    """A `dask scheduler` and two `dask worker` processes (no nanny: a killed worker stays dead)."""
    port = _free_port()
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    logs = open(tmp_path / "cluster.log", "w")  # noqa: SIM115 (closed below)
    scheduler = subprocess.Popen([*dask, "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                                 stdout=logs, stderr=logs, env=env)
    address = f"tcp://127.0.0.1:{port}"
    workers = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                                 "--no-nanny", "--no-dashboard", "--host", "127.0.0.1"], stdout=logs, stderr=logs,
                                env=env) for _ in range(2)]
    from distributed import Client

    deadline = time.monotonic() + 60
    while True:
        try:
            with Client(address, timeout=5) as client:
                if len(client.scheduler_info()["workers"]) == 2:
                    break
        except OSError:
            pass
        assert time.monotonic() < deadline, (tmp_path / "cluster.log").read_text()
        time.sleep(0.5)
    try:
        yield address, workers
    finally:
        for p in [*workers, scheduler]:
            p.kill()
            p.wait()
        logs.close()


def test_a_cluster_started_by_hand_equals_the_local_one_and_survives_a_dead_worker(serial, tmp_path,
                                                                                   hand_started_cluster):
    address, workers = hand_started_cluster
    remote = _sweep(tmp_path, "remote.parquet", scheduler=RemoteCluster(address, trusted=True))
    assert remote.engine == f"the cluster at {address}"
    _same_rows(serial, remote.frame())

    killed = []

    def kill_one_worker(fraction, what):
        if fraction > 0.2 and not killed:
            workers[0].send_signal(signal.SIGKILL)
            killed.append(what)

    survived = _sweep(tmp_path, "killed.parquet", scheduler=RemoteCluster(address, trusted=True),
                      progress=kill_one_worker)
    assert killed, "the sweep ended before a worker could be killed"
    assert workers[0].wait(timeout=10) == -signal.SIGKILL
    _same_rows(serial, survived.frame())


def test_a_cluster_that_loses_every_worker_ends_the_sweep_keeping_its_rows(tmp_path, hand_started_cluster,
                                                                           monkeypatch):
    from moldosc.sweeps import cluster

    monkeypatch.setattr(cluster, "WORKERLESS_S", 3.0)
    address, workers = hand_started_cluster
    killed = []

    def kill_every_worker(fraction, what):
        if fraction > 0.2 and not killed:
            for w in workers:
                w.send_signal(signal.SIGKILL)
            killed.append(what)

    with pytest.raises(ConfigError, match="no workers for 3 s.*--resume"):
        sweep(PLANT, space_of(PLANT, grids=["beam.mold_mass=±20%:40"]), metrics=["poles"], controller="imc",
              out=tmp_path / "s.parquet", scheduler=RemoteCluster(address, trusted=True), progress=kill_every_worker)
    kept = pd.concat([pd.read_parquet(p) for p in (tmp_path / "s.parquet.parts").glob("part-*.parquet")])
    assert 0 < len(kept) < 40


def test_workers_running_other_code_are_refused(hand_started_cluster, monkeypatch):
    from moldosc.sweeps import cluster

    address, _ = hand_started_cluster
    monkeypatch.setattr(cluster, "code_fingerprint", lambda: "0123456789abcdef")
    with pytest.raises(ConfigError, match="runs other moldosc code"):
        _sweep(scheduler=RemoteCluster(address, trusted=True))


def test_an_interrupted_sweep_resumes_with_only_the_missing_samples(serial, tmp_path):
    parts = _interrupted(tmp_path)
    held = pd.concat([pd.read_parquet(p) for p in parts.glob("part-*.parquet")])
    assert 0 < len(held) < len(serial)
    assert not (tmp_path / "s.parquet").exists()
    with pytest.raises(ConfigError, match="--resume"):
        _sweep(tmp_path, scheduler="serial")
    resumed = _sweep(tmp_path, scheduler="serial", resume=True)
    assert resumed.computed == len(serial) - len(held)
    _same_rows(serial, resumed.frame())
    assert not parts.exists()


def test_resume_refuses_another_sweep_and_nothing_to_resume(tmp_path):
    (tmp_path / "s.parquet.parts").mkdir()
    (tmp_path / "s.parquet.parts" / "sweep.json").write_text(
        _sweep(scheduler="serial").spec.to_json().replace('"duration_s": 3.0', '"duration_s": 4.0'))
    with pytest.raises(ConfigError, match="another sweep .*duration_s"):
        _sweep(tmp_path, scheduler="serial", resume=True)
    with pytest.raises(ConfigError, match="no interrupted sweep"):
        _sweep(tmp_path, "other.parquet", scheduler="serial", resume=True)


@pytest.mark.parametrize("grid, expected", [
    (["beam.mold_mass=-200:2000:3"], "beam.mold_mass = -200 .an end of the range.*outside"),
    (["beam.nothing=1:2:3"], "no key 'nothing'"),
])
def test_bad_spaces_are_refused_before_any_work(tmp_path, grid, expected):
    with pytest.raises(ConfigError, match=expected):
        sweep(PLANT, space_of(PLANT, grids=grid), out=tmp_path / "s.parquet", scheduler="serial")
    assert list(tmp_path.iterdir()) == []


def test_an_unreachable_scheduler_is_refused_before_any_work(tmp_path):
    address = f"tcp://127.0.0.1:{_free_port()}"
    with pytest.raises(ConfigError, match="cannot reach it"):
        _sweep(tmp_path, scheduler=RemoteCluster(address, trusted=True))
    with pytest.raises(ConfigError, match="local, serial or a scheduler's address"):
        _sweep(tmp_path, "b.parquet", scheduler="http://127.0.0.1:8786")


def test_every_sample_keeps_its_row_whatever_happens_to_it():
    """A gain that makes the loop unstable (with a spool that does not limit it first): the run leaves the
    stroke, and its row says when and why."""
    plant = PLANT.with_section("servo", spool_limit=0.05)
    space = space_of(plant, grids=["operation.gain=0.6:6:2"])
    frame = sweep(plant, space, metrics=["harmonics", "poles"], controller="p", duration=DURATION,
                  scheduler="serial").frame()
    ok, bad = frame.iloc[0], frame.iloc[1]
    assert ok["status"] == "ok" and ok["stable"]
    assert bad["status"] == "diverged"
    assert 0 < bad["diverged_at_s"] < DURATION
    assert "stopped at t =" in bad["error"] and "end of its stroke" in bad["error"]
    assert not bad["stable"]
    assert np.isnan(bad["mold_h2_m"])


def test_batches_hold_half_a_second_and_every_worker_gets_several():
    assert batch_size(1000, 2, 0.05) == 10
    assert batch_size(16, 2, 0.001) == 2
    assert batch_size(1, 8, 10.0) == 1


def test_cli_sweep_writes_the_table_and_a_report(tmp_path, capsys):
    out, report = tmp_path / "t.parquet", tmp_path / "rep"
    code = main(["sweep", "nucor-testbed", "--controller", "imc", "--grid", "beam.mold_mass=-10%:+10%:3",
                 "--metric", "poles,resonance", "--duration", "3", "--scheduler", "serial", "--out", str(out),
                 "--report", str(report)])
    assert code == 0
    assert "3 samples (3 ok)" in capsys.readouterr().out
    assert len(pd.read_parquet(out)) == 3
    assert sorted(p.name for p in report.iterdir()) == ["curves.png", "report.md", "summary.json"]


@pytest.mark.parametrize("args, expected", [
    (["--grid", "beam.mold_mass=1:2:3", "--sample", "servo.underlap=±10%", "--samples", "8"], "not both"),
    (["--sample", "servo.underlap=±10%", "--samples", "12"], "power of 2"),
    (["--grid", "beam.mold_mass=1:2:3", "--metric", "nonsense"], "--metric: metric = nonsense"),
    (["--grid", "beam.mold_mass=1000:3000:3", "--workers", "2", "--scheduler", "serial"], "serial sweep is one"),
])
def test_cli_errors_are_one_line(tmp_path, capsys, args, expected):
    code = main(["sweep", "nucor-testbed", *args, "--out", str(tmp_path / "t.parquet")])
    err = capsys.readouterr().err
    assert code == 2
    assert expected in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "t.parquet.parts").exists()


def _interrupted(tmp_path, name="s.parquet"):
    calls = []

    def interrupt(fraction, what):
        calls.append(fraction)
        if len(calls) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _sweep(tmp_path, name, scheduler="serial", progress=interrupt)
    return tmp_path / f"{name}.parts"


def test_resume_refuses_parts_that_are_not_this_sweeps(tmp_path):
    parts = _interrupted(tmp_path)
    (parts / "part-000000500-deadbeef.parquet").write_text("garbage")
    with pytest.raises(ConfigError, match="part-000000500-deadbeef.parquet' is not a part of this sweep .not Parquet"):
        _sweep(tmp_path, scheduler="serial", resume=True)
    (parts / "part-000000500-deadbeef.parquet").unlink()
    part = next(parts.glob("part-*.parquet"))
    table = pq.read_table(part)
    import pyarrow as pa

    shifted = table.set_column(0, "sample", pa.array([1000 + i for i in range(len(table))], pa.int64()))
    pq.write_table(shifted, part)
    with pytest.raises(ConfigError, match="sample 1000 is not one of the 12"):
        _sweep(tmp_path, scheduler="serial", resume=True)


def test_ctrl_c_at_a_terminal_ends_a_local_sweep_in_two_lines(tmp_path):
    """Ctrl-C reaches the whole process group: the workers leave it to the command, which keeps what it has."""
    command = [sys.executable, "-m", "moldosc.cli", "sweep", "nucor-testbed", "--grid", "beam.mold_mass=±10%:2000",
               "--metric", "poles", "--duration", "3", "--workers", "2", "--out", str(tmp_path / "k.parquet")]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    process = subprocess.Popen(command, stderr=subprocess.PIPE, stdout=subprocess.PIPE, env=env,
                               start_new_session=True)
    deadline = time.monotonic() + 120
    while not list((tmp_path / "k.parquet.parts").glob("sweep.json")):
        assert time.monotonic() < deadline and process.poll() is None, process.communicate()
        time.sleep(0.2)
    time.sleep(5)  # the first sample (computed here) and a few batches
    os.killpg(process.pid, signal.SIGINT)
    _, err = process.communicate(timeout=60)
    text = err.decode()
    assert process.returncode == 130, text
    assert "Traceback" not in text
    assert text.strip().splitlines()[-2:] == [
        f"moldosc sweep: the finished samples are kept in {tmp_path / 'k.parquet.parts'}; give the same command with "
        "--resume to compute the rest", "moldosc sweep: interrupted"]
    assert list((tmp_path / "k.parquet.parts").glob("part-*.parquet"))


def test_resume_refuses_a_tampered_spec_and_conflicting_parts(tmp_path):
    parts = _interrupted(tmp_path)
    manifest = parts / "sweep.json"
    good = manifest.read_text()
    for text, expected in (("[]", "not a moldosc sweep's specification"), ("42", "not a moldosc sweep's"),
                           (good.replace('"metrics": [', '"extra": 1, "metrics": ['), "its keys are"),
                           (good.replace('"metrics": ["poles", "harmonics", "resonance"]', '"metrics": null'),
                            "not a sweep specification")):
        manifest.write_text(text)
        with pytest.raises(ConfigError, match=expected):
            _sweep(tmp_path, scheduler="serial", resume=True)
    manifest.write_text(good)
    part = next(parts.glob("part-*.parquet"))
    table = pq.read_table(part)
    mold = table.column("mold_h1_m").to_numpy() * 100
    import pyarrow as pa

    pq.write_table(table.set_column(table.schema.get_field_index("mold_h1_m"), "mold_h1_m", pa.array(mold)),
                   parts / "part-000000000-0000aaaa.parquet")
    with pytest.raises(ConfigError, match="has two different rows"):
        _sweep(tmp_path, scheduler="serial", resume=True)
    (parts / "part-000000000-0000aaaa.parquet").unlink()
    status = table.column("status").to_pylist()
    pq.write_table(table.set_column(table.schema.get_field_index("status"), "status",
                                    pa.array(["hacked"] + status[1:])), part)
    with pytest.raises(ConfigError, match="status 'hacked' is none of"):
        _sweep(tmp_path, scheduler="serial", resume=True)


def test_two_sweeps_never_write_one_folder(tmp_path):
    from moldosc.sweeps.evaluate import SweepSpec
    from moldosc.sweeps.store import SweepStore

    spec = SweepSpec.from_json(_sweep(scheduler="serial").spec.to_json())
    first = SweepStore(tmp_path / "s.parquet", spec, 12)
    first.open(resume=False)
    with pytest.raises(ConfigError, match="another sweep is writing"):
        SweepStore(tmp_path / "s.parquet", spec, 12).open(resume=True)


def test_a_run_too_short_for_its_summary_is_refused_before_any_sample(tmp_path):
    # Before, every row came back `invalid` with exit 0; `simulate` refuses the same duration up front.
    with pytest.raises(ConfigError, match="duration = 0.5 s: the summary analyses the last 11 whole periods"):
        sweep(PLANT, space_of(PLANT, grids=["beam.mold_mass=2000:2500:2"]), metrics=["harmonics"], duration=0.5,
              out=tmp_path / "s.parquet", scheduler="serial")
    assert list(tmp_path.iterdir()) == []
    # Metrics without a run need no duration.
    sweep(PLANT, space_of(PLANT, grids=["beam.mold_mass=2000:2500:2"]), metrics=["resonance"], duration=0.5,
          scheduler="serial")
