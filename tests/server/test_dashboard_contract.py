"""The dashboard reads only fields the WebSocket schema has.

The field accesses on frames are read out of ``static/*.js`` the way the dashboard makes them:
the message listener hands each frame type to a statement (``if (frame.type === "telemetry")
onTelemetry(frame)``); in a function that gets a frame, or part of one, every chain on its
parameter counts (``frame.guidance.cross_track_m``), and so do aliases (``const h =
frame.headings`` then ``h.true_rad``), calls that pass the frame or part of it on
(``renderMetrics(frame.metrics)``, then ``m.mean_abs_x_dev_m`` in it), and indexing by a
variable that runs over a constant list of names (``SWITCHES.some((k) => … frame.mode[k])``).
Each path found must exist in the JSON Schema of that frame type, as ``GET /api/schema/ws``
publishes it. An event's ``data`` is an open object: any key below it passes.
"""

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from server.schemas import ScenarioView, ws_json_schema

STATIC = Path(__file__).resolve().parents[2] / "static"

#: The frame model of each frame type in the schema's definitions.
FRAME_MODELS = {
    "hello": "HelloFrame",
    "telemetry": "TelemetryFrame",
    "nail": "NailFrame",
    "event": "EventFrame",
    "ack": "AckFrame",
    "error": "ErrorFrame",
}

IDENT = r"[A-Za-z_$][\w$]*"
CHAIN = rf"(?:\.{IDENT})+"


@dataclass(frozen=True)
class Function:
    param: str
    body: str


def functions(source: str) -> dict[str, Function]:
    """The top-level one-parameter functions of a script, by name (a body ends at the first
    ``}`` in the first column)."""
    found = {}
    for match in re.finditer(
        rf"^(?:async )?function ({IDENT})\(({IDENT})\) \{{\n(.*?)^\}}", source, re.M | re.S
    ):
        found[match.group(1)] = Function(match.group(2), match.group(3))
    return found


def name_lists(source: str) -> dict[str, list[str]]:
    """Constant arrays of strings: ``const SWITCHES = ["a", "b"];``."""
    lists = {}
    for match in re.finditer(rf"const ({IDENT}) = \[([^\]]*)\];", source):
        items = re.findall(r'"([^"]*)"', match.group(2))
        if items:
            lists[match.group(1)] = items
    return lists


def dispatch(source: str) -> list[tuple[str, str]]:
    """(frame type, statement) for each ``frame.type === "…"`` branch of a message listener."""
    return re.findall(rf'({IDENT})\.type === "(\w+)"\)\s*([^;]+);', source)


def accesses(
    code: str,
    param: str,
    prefix: tuple[str, ...],
    funcs: dict[str, Function],
    lists: dict[str, list[str]],
    seen: set[tuple[str, tuple[str, ...]]],
) -> set[tuple[str, ...]]:
    """Every field path read from ``param`` (which holds the frame's part at ``prefix``) in
    ``code``, following aliases and calls."""
    paths: set[tuple[str, ...]] = set()
    p = re.escape(param)
    # Chains on the parameter; a last segment called as a method is not a field.
    for match in re.finditer(rf"(?<![\w$.]){p}({CHAIN})(\s*\()?", code):
        parts = tuple(match.group(1)[1:].split("."))
        if match.group(2):
            parts = parts[:-1]
        if parts:
            paths.add(prefix + parts)
    # Indexing by a variable bound to a constant list of names.
    bound = {
        var: lists[name]
        for name, var in re.findall(
            rf"({IDENT})\.(?:forEach|some|every|map|filter)\(\(({IDENT})\)", code
        )
        if name in lists
    }
    for match in re.finditer(rf"(?<![\w$.]){p}((?:\.{IDENT})*)\[({IDENT})\]", code):
        base = tuple(match.group(1)[1:].split(".")) if match.group(1) else ()
        for item in bound.get(match.group(2), ()):
            paths.add(prefix + base + (item,))
    # Aliases: const h = frame.headings;
    for alias, chain in re.findall(rf"(?:const|let|var) ({IDENT}) = {p}({CHAIN});", code):
        paths |= accesses(code, alias, prefix + tuple(chain[1:].split(".")), funcs, lists, seen)
    # Calls that hand the frame, or a part of it, to a function of the script.
    for callee, chain in re.findall(rf"(?<![\w$.])({IDENT})\({p}((?:\.{IDENT})*)\)", code):
        if callee not in funcs:
            continue
        sub = prefix + (tuple(chain[1:].split(".")) if chain else ())
        if (callee, sub) in seen:
            continue
        seen.add((callee, sub))
        target = funcs[callee]
        paths |= accesses(target.body, target.param, sub, funcs, lists, seen)
    return paths


def frame_reads(source: str) -> set[tuple[str, tuple[str, ...]]]:
    """(frame type, field path) for every read of a frame in a script."""
    funcs = functions(source)
    lists = name_lists(source)
    reads: set[tuple[str, tuple[str, ...]]] = set()
    for var, kind, statement in dispatch(source):
        for path in accesses(statement, var, (), funcs, lists, set()):
            reads.add((kind, path))
    return reads


def resolve(schema: dict[str, Any], node: dict[str, Any]) -> dict[str, Any]:
    while "$ref" in node:
        node = schema["$defs"][node["$ref"].rsplit("/", 1)[-1]]
    return node


def has_path(schema: dict[str, Any], node: dict[str, Any], path: tuple[str, ...]) -> bool:
    node = resolve(schema, node)
    if not path:
        return True
    for branch in node.get("anyOf", []) + node.get("oneOf", []) + node.get("allOf", []):
        if has_path(schema, branch, path):
            return True
    properties = node.get("properties", {})
    if path[0] in properties:
        return has_path(schema, properties[path[0]], path[1:])
    # An open object (an event's data) takes any key below it.
    return node.get("type") == "object" and node.get("additionalProperties") is True


def missing(reads: set[tuple[str, tuple[str, ...]]]) -> list[str]:
    schema = ws_json_schema()
    return sorted(
        f"{kind}: {'.'.join(path)}"
        for kind, path in reads
        if kind not in FRAME_MODELS
        or not has_path(schema, schema["$defs"][FRAME_MODELS[kind]], path)
    )


def dashboard_reads() -> set[tuple[str, tuple[str, ...]]]:
    reads: set[tuple[str, tuple[str, ...]]] = set()
    for script in sorted(STATIC.glob("*.js")):
        reads |= frame_reads(script.read_text(encoding="utf-8"))
    return reads


def test_every_frame_field_the_dashboard_reads_is_in_the_schema() -> None:
    reads = dashboard_reads()
    # The extraction sees the dashboard's reads of every kind: direct, through an alias, a
    # call, and indexing over a list of names.
    for expected in (
        ("telemetry", ("seq",)),
        ("telemetry", ("guidance", "cross_track_m")),
        ("telemetry", ("headings", "true_rad")),
        ("telemetry", ("wheels", "right", "measured_rad_s")),
        ("telemetry", ("metrics", "mean_abs_x_dev_m")),
        ("telemetry", ("faults", "gyro_drift", "active")),
        ("telemetry", ("mode", "nail_correction")),
        ("telemetry", ("speed",)),
        ("nail", ("delta_d_m",)),
        ("event", ("data", "reason")),
        ("error", ("detail",)),
        ("telemetry", ("filter", "p_heading_rad2")),
        ("telemetry", ("filter", "innovation_variance_rad2")),
        ("telemetry", ("wheels", "left", "kp")),
        ("nail", ("twin",)),
        ("hello", ("status", "speed")),
    ):
        assert expected in reads, f"{expected} not found among {sorted(reads)}"
    assert missing(reads) == []


def test_the_navigation_the_dashboard_shows_is_read_from_the_schemas_fields() -> None:
    """The guide line and the stall watch (the badges, the banner, the CSV) and the events
    that mark their changes."""
    reads = dashboard_reads()
    for path in (
        ("navigation", "line", "state"),
        ("navigation", "line", "missed_in_row"),
        ("navigation", "line", "cross_sigma_m"),
        ("navigation", "line", "since_t_s"),
        ("navigation", "line", "response"),
        ("navigation", "stalled"),
    ):
        assert ("telemetry", path) in reads, path
    for key in ("state", "previous", "reason", "stalled", "progress_m"):
        assert ("event", ("data", key)) in reads, key
    assert missing(reads) == []
    # A field the schema lacks is still caught, below navigation too.
    assert missing({("telemetry", ("lines",)), ("telemetry", ("navigation", "line", "lost"))}) == [
        "telemetry: lines",
        "telemetry: navigation.line.lost",
    ]


@pytest.mark.parametrize(
    ("old", "new", "reported"),
    [
        ("m.mean_abs_x_dev_m", "m.mean_x_dev_m", "telemetry: metrics.mean_x_dev_m"),
        ("h.filtered_rad", "h.filter_rad", "telemetry: headings.filter_rad"),
        ("frame.guidance.cross_track_m", "frame.cross_track_m", "telemetry: cross_track_m"),
        ("w.left.setpoint_rad_s", "w.left.set_rad_s", "telemetry: wheels.left.set_rad_s"),
        ('"nail_correction"]', '"nail_fix"]', "telemetry: mode.nail_fix"),
        ("frame.delta_d_m === null", "frame.delta_m === null", "nail: delta_m"),
        ("drift.bias_dps", "drift.bias", "telemetry: faults.gyro_drift.bias"),
        ("nav.line.state", "nav.line.status", "telemetry: navigation.line.status"),
        ("nav.stalled", "nav.stall", "telemetry: navigation.stall"),
        ("frame.navigation;", "frame.guide;", "telemetry: guide.line.state"),
    ],
)
def test_a_field_renamed_in_the_dashboard_is_caught(old: str, new: str, reported: str) -> None:
    source = (STATIC / "app.js").read_text(encoding="utf-8")
    assert old in source
    assert reported in missing(frame_reads(source.replace(old, new)))


def test_the_scenario_the_dashboard_shows_is_read_from_the_schemas_fields() -> None:
    """The scenario box: the sim status's ``scenario`` (in the hello frame and ``GET
    /api/sim``), and the fitted values of ``GET /api/views/scenario``."""
    reads = dashboard_reads()
    for path in (
        ("status", "scenario", "name"),
        ("status", "scenario", "origin"),
        ("status", "scenario", "fit", "id"),
        ("status", "scenario", "fit", "source"),
        ("status", "scenario", "fit", "parameters"),
    ):
        assert ("hello", path) in reads, path
    assert missing(reads) == []

    source = "\n".join(p.read_text(encoding="utf-8") for p in sorted(STATIC.glob("*.js")))
    funcs = functions(source)
    view = funcs["renderFitted"]
    fitted = accesses(view.body, view.param, (), funcs, name_lists(source), set())
    # The items of ``view.fitted`` are read through the loop's variable.
    items = re.findall(rf"for \(const ({IDENT}) of {re.escape(view.param)}\.fitted\)", view.body)
    assert items, "renderFitted no longer loops over view.fitted"
    for item in items:
        fitted |= {("fitted", *p) for p in accesses(view.body, item, (), funcs, {}, set())}
    assert ("fitted",) in fitted and ("fitted", "name") in fitted and ("fitted", "value") in fitted
    schema = ScenarioView.model_json_schema(mode="serialization")
    for path in fitted:
        node = resolve(schema, schema)
        for i, part in enumerate(path):
            node = resolve(schema, node)
            if node.get("type") == "array":
                node = resolve(schema, node["items"])
            assert part in node.get("properties", {}), (
                f"ScenarioView has no {'.'.join(path[: i + 1])}"
            )
            node = node["properties"][part]
