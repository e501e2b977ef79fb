"""``report.md``: every experiment's section, in reading order, behind a short summary."""

import json
from collections.abc import Sequence

from experiments.output import Context, Section, seeds_note, write_text


def write_report(ctx: Context, sections: Sequence[Section]) -> str:
    """Write ``report.md`` into the output directory; return its text."""
    verdicts = [line for section in sections for line in section.verdicts]
    overrides = (
        f"`--config {ctx.config_file}`, overriding the defaults with:\n\n```json\n"
        f"{json.dumps(ctx.overrides, indent=2, ensure_ascii=False)}\n```"
        if ctx.config_file
        else "the default configuration (no `--config`)."
    )
    lines = [
        "# agv-twin: reproduction of Zhang et al. 2019",
        "",
        'Zhang Dong et al., "Design and Implementation of Improved Inertial Navigation System for '
        'AGV", *Machine Building & Automation* 2019(4):192–195, reproduced on the digital twin.',
        "",
        f"- Command: `{ctx.command}`" if ctx.command else "",
        f"- Seeds: {seeds_note(ctx.seeds)}; the same seeds in every mode and variant (paired "
        "comparisons); the numbers do not depend on the number of processes.",
        f"- Configuration: {overrides}",
        f"- Error budget: {ctx.config.budget}; navigation profiles of the improved mode: "
        f"{', '.join(ctx.profiles)}.",
        "",
        "## At a glance: the targets, met or not, and what stands out",
        "",
        *[f"- {line}" for line in verdicts],
        "",
    ]
    for section in sections:
        lines += [section.markdown, ""]
    text = "\n".join(line for line in lines if line is not None)
    write_text(ctx.out / "report.md", text)
    return text
