"""The ``agv-twin`` command: ``serve`` the real-time service, run an ``experiment``,
``calibrate`` the twin to a real vehicle.

    agv-twin serve [--host H] [--port P] [--viser-port P] [--no-scene] [--seed N] [--config FILE]
                   [--speed X] [--tick-rate HZ] [--stream-rate HZ] [--paused] [--log-level L]
    agv-twin experiment ...      (everything after it goes to experiments)
    agv-twin calibrate ...       (everything after it goes to calibration)
    agv-twin --version

Flags win over the environment (``AGV_TWIN_*``), which wins over the defaults.
"""

import argparse
import importlib
import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from server.version import VERSION


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="agv-twin", description="A digital twin of an AGV with an improved INS."
    )
    parser.add_argument("--version", action="version", version=f"agv-twin {VERSION}")
    sub = parser.add_subparsers(dest="command", metavar="{serve,experiment,calibrate}")
    serve = sub.add_parser(
        "serve",
        help="run the real-time service (REST, WebSocket telemetry)",
        description="Run the twin in real time behind a REST API and a WebSocket stream.",
    )
    serve.add_argument("--host", help="interface to listen on (default 127.0.0.1)")
    serve.add_argument("--port", dest="api_port", type=int, help="API port (default 8000)")
    serve.add_argument("--viser-port", type=int, help="port of the viser 3-D scene (8080)")
    serve.add_argument(
        "--no-scene",
        dest="scene",
        action="store_false",
        default=None,
        help="do not serve the viser 3-D scene",
    )
    serve.add_argument("--seed", type=int, help="seed of the first run (default 0)")
    serve.add_argument(
        "--config", dest="config_file", type=Path, help="a TwinConfig as JSON or YAML"
    )
    serve.add_argument("--speed", type=float, help="speed factor, 0.1 to 50 (default 1)")
    serve.add_argument(
        "--tick-rate", dest="tick_rate_hz", type=float, help="loop ticks per second (100)"
    )
    serve.add_argument(
        "--stream-rate", dest="stream_rate_hz", type=float, help="telemetry frames per second (50)"
    )
    serve.add_argument(
        "--paused", dest="start_paused", action="store_true", default=None, help="start paused"
    )
    serve.add_argument(
        "--log-level", choices=["critical", "error", "warning", "info", "debug"], help="(info)"
    )
    sub.add_parser(
        "experiment",
        help="run an experiment (the experiments extra; arguments go to it)",
        add_help=False,
    )
    sub.add_parser(
        "calibrate",
        help="fit the twin's unknowns to a real vehicle's figures (arguments go to it)",
        add_help=False,
    )
    return parser


def settings_from_args(args: argparse.Namespace) -> Any:
    """ServerSettings from the environment, overridden by the flags that were given."""
    from server.settings import ServerSettings

    names = (
        "host",
        "api_port",
        "viser_port",
        "scene",
        "seed",
        "config_file",
        "speed",
        "tick_rate_hz",
        "stream_rate_hz",
        "start_paused",
        "log_level",
    )
    overrides = {n: getattr(args, n) for n in names if getattr(args, n, None) is not None}
    return ServerSettings(**overrides)


def _serve(args: argparse.Namespace) -> int:
    # The service's imports are heavy; `agv-twin experiment` and `--version` do without them.
    from server.commands import file_scenario_info
    from server.serve import addresses, serve
    from server.settings import InsecureBindError, check_exposure, load_scenario_for
    from twin import ConfigFileError

    try:
        settings = settings_from_args(args)
        check_exposure(settings)
        load_scenario_for(settings)
        file_scenario_info(settings)
    except InsecureBindError as exc:
        print(f"agv-twin serve: {exc}", file=sys.stderr)
        return 2
    except ValidationError as exc:
        print(f"agv-twin serve: invalid settings:\n{exc}", file=sys.stderr)
        return 2
    except ConfigFileError as exc:
        print(f"agv-twin serve: {exc}", file=sys.stderr)
        return 2
    for name, url in addresses(settings).items():
        print(f"{name:>10}: {url}")
    print(
        f"{'steering':>10}: "
        + ("token required (AGV_TWIN_TOKEN)" if settings.token else "open (loopback only)")
    )
    sys.stdout.flush()
    serve(settings)
    exit_now()
    return 0


def exit_now() -> None:
    """End the process once the service has shut down: logs and output flushed, then no
    interpreter teardown. Everything the service holds is closed by then (sockets, the loop,
    the scene, recordings); the teardown of the modules and objects left is pure cost, and on
    a loaded machine it took seconds more than the shutdown itself."""
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


#: Sub-commands that belong to a package of their own, with its own parser (--help included).
PACKAGE_COMMANDS = {"experiment": "experiments", "calibrate": "calibration"}


def _package_command(command: str, argv: list[str]) -> int:
    # The packages themselves are light; a missing dependency of the `experiments` extra is
    # reported (exit 2, naming the extra) by their main().
    package = PACKAGE_COMMANDS[command]
    try:
        module = importlib.import_module(package)
    except ImportError as exc:
        missing = isinstance(exc, ModuleNotFoundError) and exc.name == package
        reason = "it is not part of this installation" if missing else str(exc)
        print(f"agv-twin {command}: cannot import {package}: {reason}", file=sys.stderr)
        return 2
    result = module.main(argv)
    return result if isinstance(result, int) else 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # Everything after `experiment` or `calibrate` belongs to that package's own parser.
    if argv and argv[0] in PACKAGE_COMMANDS:
        return _package_command(argv[0], argv[1:])
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command == "serve":
        return _serve(args)
    parser.print_help()
    return 2


if __name__ == "__main__":
    sys.exit(main())
