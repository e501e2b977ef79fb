"""Sweeps as a user runs them: under either executor, interrupted, killed, resumed.

Each comparison is of the bytes of ``table3.json``: the same seeds must give the same file
whether the runs were computed by the process pool or a Dask cluster, in one go or across a
kill and a resume. The Dask runs and the killed runs are commands in their own process group,
as a user's would be; the group is killed at the end of each, so no worker outlives a test.
"""

import contextlib
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from experiments import main
from experiments.cluster import ClusterError, run_checked
from experiments.drive import drive
from experiments.store import code_digest, result_modules

ROOT = Path(__file__).resolve().parents[2]
#: One profile and one lap (table3's defaults drive both profiles, the trapezoid five laps).
ONE_LAP = ["--profile", "extended", "--laps", "1"]
TABLE3 = ["table3", "--seeds", "2", *ONE_LAP, "--jobs", "2"]
#: table3 --seeds 2, one profile: two paths, two modes, two seeds.
TABLE3_RUNS = 8
DEADLINE_S = 300.0
COUNTS = re.compile(r"runs: (\d+) computed, (\d+) read from")


def _run(*argv: str | Path) -> int:
    return main([str(a) for a in argv])


def _counts(text: str) -> tuple[int, int]:
    found = COUNTS.findall(text)
    assert found, text
    computed, reused = found[-1]
    return int(computed), int(reused)


def run_files(out: Path) -> list[Path]:
    return [f for f in (out / "runs").glob("*/*.json") if f.name != "config.json"]


def _sigint_as_in_a_terminal() -> None:
    """In the child before it runs: SIGINT's default action, as a command typed at a terminal
    has it. A suite started in the background (``scripts/test &``) has SIGINT ignored, every
    child inherits that, and Python then leaves it ignored: a Ctrl-C would never arrive."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


class Command:
    """``python -m experiments ARGS`` (or another module's) in a process group of its own."""

    def __init__(
        self, *argv: str | Path, env: dict[str, str] | None = None, module: str = "experiments"
    ) -> None:
        self.process = subprocess.Popen(
            [sys.executable, "-m", module, *map(str, argv)],
            cwd=ROOT,
            env={**os.environ, **(env or {})},
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
            preexec_fn=_sigint_as_in_a_terminal,
        )

    def wait(self) -> tuple[int, str, str]:
        stdout, stderr = self.process.communicate(timeout=DEADLINE_S)
        return self.process.returncode, stdout, stderr

    def signal(self, number: int, group: bool = False) -> None:
        if group:
            os.killpg(self.process.pid, number)
        else:
            self.process.send_signal(number)

    def close(self) -> None:
        """Kill whatever is left of the command's process group."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.process.pid, signal.SIGKILL)
        if self.process.returncode is None:
            self.process.communicate(timeout=DEADLINE_S)


@pytest.fixture
def command() -> Iterator[type[Command]]:
    started: list[Command] = []

    class Tracked(Command):
        def __init__(
            self, *argv: str | Path, env: dict[str, str] | None = None, module: str = "experiments"
        ) -> None:
            super().__init__(*argv, env=env, module=module)
            started.append(self)

    yield Tracked
    for each in started:
        each.close()


def wait_for_runs(out: Path, at_least: int, process: Command) -> None:
    """Poll until ``at_least`` runs are on disk (the command still running)."""
    deadline = time.monotonic() + DEADLINE_S
    while len(run_files(out)) < at_least:
        assert process.process.poll() is None, "the command ended before it could be stopped"
        assert time.monotonic() < deadline, "no runs written in time"
        time.sleep(0.05)


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """table3 --seeds 2 in one go, on the process pool."""
    out = tmp_path_factory.mktemp("reference")
    assert _run(*TABLE3, "--out", out, "--no-progress") == 0
    return out


def test_dask_gives_the_same_bytes_as_the_process_pool_and_shows_progress(
    reference: Path, tmp_path: Path, command: type[Command]
) -> None:
    out = tmp_path / "dask"
    code, stdout, stderr = command(*TABLE3, "--executor", "dask", "--out", out).wait()
    assert code == 0, stderr
    assert (out / "table3.json").read_bytes() == (reference / "table3.json").read_bytes()
    assert (out / "table3.md").read_bytes() == (reference / "table3.md").read_bytes()
    assert _counts(stdout) == (TABLE3_RUNS, 0)
    # A progress bar per path went from 0 to its 4 runs, as it does on the process pool.
    per_path = TABLE3_RUNS // 2
    assert "table3: 100%" in stderr and f"{per_path}/{per_path}" in stderr
    assert "Traceback" not in stderr


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


def test_a_running_cluster_gives_the_same_bytes(
    reference: Path, tmp_path: Path, command: type[Command]
) -> None:
    """``--scheduler``: a scheduler and two workers started by Dask's own command line, as the
    compose file's sweep profile starts them."""
    address = f"tcp://127.0.0.1:{_free_port()}"
    here = {"PYTHONPATH": str(ROOT)}  # the workers run this checkout, as the image would
    port = address.rsplit(":", 1)[1]
    command("scheduler", "--host", "127.0.0.1", "--port", port, "--no-dashboard", module="dask")
    for _ in range(2):
        command(
            "worker", address, "--nworkers", "1", "--nthreads", "1", "--no-dashboard",
            env=here, module="dask",
        )  # fmt: skip
    out = tmp_path / "cluster"
    code, stdout, stderr = command(
        *TABLE3, "--executor", "dask", "--scheduler", address, "--out", out, "--no-progress"
    ).wait()
    assert code == 0, stderr
    assert _counts(stdout) == (TABLE3_RUNS, 0)
    assert (out / "table3.json").read_bytes() == (reference / "table3.json").read_bytes()


def test_a_worker_with_other_code_refuses_the_run() -> None:
    modules = result_modules(drive)
    assert run_checked(code_digest(modules), modules, divmod, 7, 2) == (3, 1)
    with pytest.raises(ClusterError, match="other code"):
        run_checked("0" * 64, modules, divmod, 7, 2)


def test_a_resumed_sweep_recomputes_nothing(
    reference: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "again"
    # The runs of the reference, as a sweep that finished would have left them.
    shutil.copytree(reference / "runs", out / "runs")
    capsys.readouterr()
    assert _run(*TABLE3, "--out", out, "--no-progress", "--resume") == 0
    assert _counts(capsys.readouterr().out) == (0, TABLE3_RUNS)
    assert (out / "table3.json").read_bytes() == (reference / "table3.json").read_bytes()


def test_a_killed_sweep_resumes_to_the_same_bytes(
    reference: Path, tmp_path: Path, command: type[Command], capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "killed"
    sweep = command(*TABLE3, "--out", out, "--no-progress")
    wait_for_runs(out, 2, sweep)
    sweep.signal(signal.SIGKILL)
    assert sweep.wait()[0] == -signal.SIGKILL
    sweep.close()
    done = len(run_files(out))
    assert 2 <= done < TABLE3_RUNS
    assert not (out / "table3.json").exists()
    # Every file on disk is whole: the kill landed between writes or on a temporary file.
    for file in run_files(out):
        assert json.loads(file.read_text())["format"] == 1
    capsys.readouterr()
    assert _run(*TABLE3, "--out", out, "--no-progress", "--resume") == 0
    assert _counts(capsys.readouterr().out) == (TABLE3_RUNS - done, done)
    assert (out / "table3.json").read_bytes() == (reference / "table3.json").read_bytes()
    assert _run(*TABLE3, "--out", out, "--no-progress", "--resume") == 0
    assert _counts(capsys.readouterr().out) == (0, TABLE3_RUNS)


def test_ctrl_c_on_a_dask_sweep_keeps_the_finished_runs(
    reference: Path, tmp_path: Path, command: type[Command], capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "interrupted"
    sweep = command(*TABLE3, "--executor", "dask", "--out", out, "--no-progress")
    wait_for_runs(out, 2, sweep)
    sweep.signal(signal.SIGINT, group=True)  # what Ctrl-C in a terminal does
    code, _, stderr = sweep.wait()
    assert code == 130, stderr
    assert "interrupted" in stderr and "--resume" in stderr
    assert "Traceback" not in stderr  # the workers ignore it; the command stops the sweep
    done = len(run_files(out))
    assert done < TABLE3_RUNS
    # Resumed on the process pool: the runs do not remember where they were computed.
    capsys.readouterr()
    assert _run(*TABLE3, "--out", out, "--no-progress", "--resume") == 0
    assert _counts(capsys.readouterr().out) == (TABLE3_RUNS - done, done)
    assert (out / "table3.json").read_bytes() == (reference / "table3.json").read_bytes()


def test_a_changed_configuration_is_not_mixed_with_old_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    args = ["table3", "--seeds", "1", "--paths", "trapezoid", *ONE_LAP, "--jobs", "1"]
    args.append("--no-progress")
    first = tmp_path / "first.yaml"
    first.write_text("gyro:\n  drift: {bias_dps: 0.1}\n")
    second = tmp_path / "second.yaml"
    second.write_text("gyro:\n  drift: {bias_dps: 0.2}\n")
    assert _run(*args, "--out", out, "--config", first) == 0
    assert _counts(capsys.readouterr().out) == (2, 0)
    assert _run(*args, "--out", out, "--config", second, "--resume") == 0
    assert _counts(capsys.readouterr().out) == (2, 0)
    assert len(list((out / "runs").iterdir())) == 4  # two modes × two configurations
    assert _run(*args, "--out", out, "--config", first, "--resume") == 0
    assert _counts(capsys.readouterr().out) == (0, 2)


def test_executor_options_are_checked_before_anything_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert _run("table3", "--scheduler", "tcp://127.0.0.1:8786", "--out", out) == 2
    assert "--executor dask" in capsys.readouterr().err
    assert _run("table3", "--executor", "threads", "--out", out) == 2
    assert "invalid choice" in capsys.readouterr().err
    assert not out.exists()


def test_an_unreachable_scheduler_is_named(tmp_path: Path, command: type[Command]) -> None:
    code, _, stderr = command(
        "table3", "--seeds", "1", "--executor", "dask", "--scheduler", "tcp://127.0.0.1:9",
        "--out", tmp_path, "--no-progress",
        env={"DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "1s"},
    ).wait()  # fmt: skip
    assert code == 1
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in stderr
    assert "Traceback" not in stderr


def test_without_distributed_the_dask_executor_names_the_extra(tmp_path: Path) -> None:
    code = (
        "import sys; sys.modules['distributed'] = None; from experiments import main; "
        f"sys.exit(main(['table3', '--executor', 'dask', '--out', {str(tmp_path)!r}]))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=DEADLINE_S,
        check=False,
    )
    assert done.returncode == 2, done.stderr
    assert "'distributed'" in done.stderr and "pip install 'agv-twin[experiments]'" in done.stderr
    assert "Traceback" not in done.stderr
