"""The container path, checked without a Docker engine: ``docker-compose config`` validates the
compose file, and the compose file, the Dockerfile and the service's settings agree.

No engine runs on the development and CI machines, so the image is not built here and the
container is not started; what is covered is that the files are valid and consistent.
"""

import os
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest
import yaml

from server.settings import ServerSettings

ROOT = Path(__file__).resolve().parents[2]
PREFIX = "AGV_TWIN_"


def compose_config(env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    """``docker-compose config`` on the project's compose file, in ``env``."""
    tool = shutil.which("docker-compose")
    if tool is None:
        pytest.skip("no docker-compose (scripts/test installs Debian's docker-compose)")
    return subprocess.run(
        [tool, "-f", str(ROOT / "docker-compose.yml"), "config"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    """The compose file as ``docker-compose config`` resolves it."""
    done = compose_config({**os.environ, "AGV_TWIN_TOKEN": "test-token"})
    assert done.returncode == 0, done.stderr
    resolved: dict[str, Any] = yaml.safe_load(done.stdout)
    return resolved


@pytest.fixture(scope="module")
def dockerfile() -> str:
    return (ROOT / "Dockerfile").read_text()


#: The Dask cluster of the ``sweep`` profile: its scheduler and its workers.
SWEEP_PROFILE = "sweep"
SCHEDULER = "scheduler"
WORKERS = ("worker-1", "worker-2")
SCHEDULER_PORT = 8786


def service(compose: dict[str, Any]) -> dict[str, Any]:
    """The one service ``docker compose up`` starts: every other is behind a profile."""
    services = compose["services"]
    assert [name for name, entry in services.items() if not entry.get("profiles")] == ["agv-twin"]
    entry: dict[str, Any] = services["agv-twin"]
    return entry


def sweep_services(compose: dict[str, Any]) -> dict[str, dict[str, Any]]:
    services: dict[str, dict[str, Any]] = compose["services"]
    return {name: entry for name, entry in services.items() if entry.get("profiles")}


def port_mapping(port: Any) -> tuple[str, int, int]:
    """(host address, published, target) of a port entry, long or short syntax."""
    if isinstance(port, dict):
        return port.get("host_ip", ""), int(port["published"]), int(port["target"])
    host, published, target = str(port).split("/")[0].rsplit(":", 2)
    return host, int(published), int(target)


def test_compose_refuses_to_start_without_a_token() -> None:
    done = compose_config({k: v for k, v in os.environ.items() if k != "AGV_TWIN_TOKEN"})
    assert done.returncode != 0 and "AGV_TWIN_TOKEN" in done.stderr


def test_environment_names_real_settings(compose: dict[str, Any]) -> None:
    environment = service(compose)["environment"]
    fields = set(ServerSettings.model_fields)
    for name in environment:
        assert name.startswith(PREFIX), name
        assert name.removeprefix(PREFIX).lower() in fields, f"{name} is not a setting"
    settings = ServerSettings(**{k.removeprefix(PREFIX).lower(): v for k, v in environment.items()})
    assert settings.host == "0.0.0.0"


def test_ports_agree_with_settings_and_dockerfile(compose: dict[str, Any], dockerfile: str) -> None:
    environment = service(compose)["environment"]
    api, viser = int(environment["AGV_TWIN_API_PORT"]), int(environment["AGV_TWIN_VISER_PORT"])
    defaults = ServerSettings.model_fields
    assert (api, viser) == (defaults["api_port"].default, defaults["viser_port"].default)
    published = {port_mapping(p) for p in service(compose)["ports"]}
    # Published on the host's loopback only: opening them wider is the user's choice.
    assert published == {("127.0.0.1", api, api), ("127.0.0.1", viser, viser)}
    exposed = re.search(r"^EXPOSE (.+)$", dockerfile, re.MULTILINE)
    assert exposed is not None and set(exposed.group(1).split()) == {str(api), str(viser)}
    assert f"AGV_TWIN_API_PORT={api}" in dockerfile and f"AGV_TWIN_VISER_PORT={viser}" in dockerfile


def test_command_is_the_console_script(compose: dict[str, Any], dockerfile: str) -> None:
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert 'agv-twin = "server.cli:main"' in pyproject
    assert service(compose)["command"] == ["agv-twin", "serve"]
    assert 'CMD ["agv-twin", "serve"]' in dockerfile


def test_health_checks_ask_healthz_on_the_api_port(
    compose: dict[str, Any], dockerfile: str
) -> None:
    api = service(compose)["environment"]["AGV_TWIN_API_PORT"]
    check = " ".join(service(compose)["healthcheck"]["test"])
    assert f"127.0.0.1:{api}/healthz" in check
    assert f"127.0.0.1:{api}/healthz" in dockerfile


def test_the_image_gets_every_package_the_service_needs(dockerfile: str) -> None:
    for folder in ("twin", "server", "experiments", "static"):
        assert re.search(rf"^COPY {folder} \./{folder}$", dockerfile, re.MULTILINE), folder
    assert 'RUN pip install ".[experiments]"' in dockerfile


# --- the sweep profile: a Dask cluster from the same image ---------------------------------------


def test_the_sweep_profile_is_a_scheduler_and_two_workers(compose: dict[str, Any]) -> None:
    sweep = sweep_services(compose)
    assert set(sweep) == {SCHEDULER, *WORKERS}
    for name, entry in sweep.items():
        assert entry["profiles"] == [SWEEP_PROFILE], name
        # The project's image, which carries the experiments and their extra (dask with it).
        assert entry["image"] == service(compose)["image"], name
        assert "build" in entry, name
    scheduler = sweep[SCHEDULER]["command"]
    assert scheduler[:2] == ["dask", "scheduler"]
    assert scheduler[scheduler.index("--port") + 1] == str(SCHEDULER_PORT)
    for name in WORKERS:
        command = sweep[name]["command"]
        assert command[:3] == ["dask", "worker", f"tcp://{SCHEDULER}:{SCHEDULER_PORT}"]
        assert command[command.index("--nthreads") + 1] == "1"
        assert SCHEDULER in sweep[name]["depends_on"]
        assert not sweep[name].get("ports")  # reached through the scheduler only


def test_the_scheduler_is_published_on_loopback_only(compose: dict[str, Any]) -> None:
    ports = {port_mapping(p) for p in sweep_services(compose)[SCHEDULER]["ports"]}
    assert ports == {("127.0.0.1", SCHEDULER_PORT, SCHEDULER_PORT)}


def test_the_documented_command_points_at_the_published_scheduler() -> None:
    command = (
        f"agv-twin experiment table3 --executor dask --scheduler tcp://127.0.0.1:{SCHEDULER_PORT}"
    )
    assert command in (ROOT / "README.md").read_text()
    assert command in (ROOT / "docker-compose.yml").read_text()
    assert "--profile sweep up" in (ROOT / "README.md").read_text()


def test_the_image_has_dask_through_the_experiments_extra(dockerfile: str) -> None:
    pyproject = (ROOT / "pyproject.toml").read_text()
    extra = pyproject[pyproject.index("experiments = [") :].split("]\n", 1)[0]
    assert '"dask[distributed]' in extra
    assert 'RUN pip install ".[experiments]"' in dockerfile
