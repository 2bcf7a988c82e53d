"""``report.md`` and ``report.html`` from one list of blocks (:class:`Document`), and the master's
description."""
from __future__ import annotations

import base64
import html
import re
from pathlib import Path


_CODE = re.compile(r"`([^`]+)`")
_BOLD = re.compile(r"\*\*([^*]+)\*\*")
_EM = re.compile(r"(?<![*\w])\*([^*]+)\*(?![*\w])")


def _inline_html(text: str) -> str:
    parts = _CODE.split(text)
    out = []
    for i, part in enumerate(parts):
        if i % 2:
            out.append(f"<code>{html.escape(part)}</code>")
        else:
            s = html.escape(part, quote=False)
            s = _BOLD.sub(r"<strong>\1</strong>", s)
            s = _EM.sub(r"<em>\1</em>", s)
            out.append(s)
    return "".join(out)


def _md_cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


class Document:
    """A report as blocks, rendered to Markdown (:meth:`markdown`) and to one self-contained
    HTML file (:meth:`html`). Inline text uses `code`, **bold** and *emphasis*."""

    def __init__(self, title: str):
        self.title = title
        self.blocks: list[tuple] = []

    def heading(self, text: str, level: int = 2):
        self.blocks.append(("h", level, text))

    def para(self, text: str):
        self.blocks.append(("p", text))

    def items(self, items: list[str]):
        if items:
            self.blocks.append(("ul", list(items)))

    def table(self, header: list[str], rows: list[list[str]]):
        self.blocks.append(("table", list(header), [list(r) for r in rows]))

    def figure(self, path: Path, caption: str, number: int):
        self.blocks.append(("fig", Path(path), caption, number))

    def code(self, text: str, lang: str = ""):
        self.blocks.append(("code", text, lang))

    def markdown(self) -> str:
        lines = [f"# {self.title}", ""]
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                lines += ["#" * b[1] + " " + b[2], ""]
            elif kind == "p":
                lines += [b[1], ""]
            elif kind == "ul":
                lines += [f"- {i}" for i in b[1]] + [""]
            elif kind == "table":
                lines.append("| " + " | ".join(_md_cell(h) for h in b[1]) + " |")
                lines.append("|" + "---|" * len(b[1]))
                lines += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in b[2]]
                lines.append("")
            elif kind == "fig":
                lines += [f"![{b[1].stem}]({b[1].name})", "",
                          f"*Figure {b[3]}.* {b[2]}", ""]
            elif kind == "code":
                lines += [f"```{b[2]}", b[1].rstrip("\n"), "```", ""]
        return "\n".join(lines)

    def html(self) -> str:
        body = [f"<h1>{_inline_html(self.title)}</h1>"]
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                body.append(f"<h{b[1]}>{_inline_html(b[2])}</h{b[1]}>")
            elif kind == "p":
                body.append(f"<p>{_inline_html(b[1])}</p>")
            elif kind == "ul":
                body.append("<ul>" + "".join(f"<li>{_inline_html(i)}</li>" for i in b[1]) + "</ul>")
            elif kind == "table":
                head = "".join(f"<th>{_inline_html(h)}</th>" for h in b[1])
                rows = "".join("<tr>" + "".join(f"<td>{_inline_html(c)}</td>" for c in r) + "</tr>"
                               for r in b[2])
                body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
            elif kind == "fig":
                data = base64.b64encode(b[1].read_bytes()).decode("ascii")
                body.append(f'<figure><img src="data:image/png;base64,{data}" '
                            f'alt="{html.escape(b[1].stem)}"><figcaption><strong>Figure '
                            f'{b[3]}.</strong> {_inline_html(b[2])}</figcaption></figure>')
            elif kind == "code":
                body.append(f"<pre><code>{html.escape(b[1])}</code></pre>")
        style = ("body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;max-width:1180px;"
                 "margin:2em auto;padding:0 1em;line-height:1.45;color:#222}"
                 "table{border-collapse:collapse;margin:1em 0;font-size:0.9em}"
                 "th,td{border:1px solid #ccc;padding:0.25em 0.5em;text-align:left;vertical-align:top}"
                 "th{background:#f3f3f3}code{background:#f4f4f4;padding:0 0.2em}"
                 "pre{background:#f7f7f7;padding:0.7em;overflow:auto;font-size:0.85em}pre code{background:none;padding:0}"
                 "figure{margin:1.5em 0}img{max-width:100%;height:auto;border:1px solid #eee}"
                 "figcaption{font-size:0.9em;color:#444;margin-top:0.3em}")
        return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
                f"<title>{html.escape(self.title.replace('`', ''))}</title>"
                f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")


_IMG = re.compile(r"<img\b[^>]*>", re.I)
_SRC = re.compile(r"""\bsrc\s*=\s*(?:"([^"]*)"|'([^']*)'|([^\s>]+))""", re.I)
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def html_image_problems(text: str) -> tuple[int, list[str]]:
    """(number of <img> tags, problems): every image of a self-contained report is a
    ``data:image/png;base64,`` URI that decodes to a PNG; anything else (an external or
    relative reference, an empty or undecodable source) is a problem. CSS ``url(...)``
    references are problems too."""
    problems = []
    tags = _IMG.findall(text)
    for i, tag in enumerate(tags):
        m = _SRC.search(tag)
        src = next((g for g in m.groups() if g is not None), "") if m else ""
        head = src[:60]
        if not src.startswith("data:image/png;base64,"):
            problems.append(f"image {i + 1}: src {head!r} is not an embedded PNG")
            continue
        try:
            data = base64.b64decode(src.split(",", 1)[1], validate=True)
        except (ValueError, base64.binascii.Error) as exc:
            problems.append(f"image {i + 1}: base64 does not decode ({exc})")
            continue
        if not data.startswith(_PNG_MAGIC) or len(data) < 100:
            problems.append(f"image {i + 1}: the data is not a PNG")
    for m in re.finditer(r"url\(\s*['\"]?([^)'\"]*)", text):
        if not m.group(1).startswith("data:"):
            problems.append(f"CSS url({m.group(1)[:60]!r}) is an external reference")
    for m in re.finditer(r"<(?:link|script)\b[^>]*(?:href|src)\s*=", text, re.I):
        problems.append(f"external resource: {m.group(0)[:80]!r}")
    return len(tags), problems


def _definitions_rows(show_wall: bool = True) -> list[list[str]]:
    from harness.report.metrics import metric_definitions
    d = metric_definitions()
    rows = [
        ("theta1 RMS err, theta1 max err", "mrad (rad in metrics.json)",
         ("theta1_rms_error", "theta1_max_error")),
        ("NRMSE vs true d", "none", ("prediction_nrmse_true",)),
        ("NRMSE vs next estimate", "none", ("prediction_nrmse_estimate",)),
        ("theta2 irregularity", "rad", ("theta2_irregularity",)),
        ("theta2 revolutions", "revolutions", ("theta2_revolutions",)),
        ("torque chatter", "none", ("torque_chatter",)),
        ("torque step RMS", "N m (torque_variation_rate: N m/s)",
         ("torque_step_rms", "torque_variation_rate")),
        ("saturated", "% of the samples", ("saturated", "saturation_fraction")),
        ("diverged", "yes / no", ("diverged",)),
    ]
    out = []
    for label, unit, keys in rows:
        out.append([label, ", ".join(f"`{k}`" for k in keys), unit, d.get(keys[0], "")])
    if show_wall:
        out.append(["wall time", "`wall_time_s`", "s", "Wall-clock time of the run (for an "
                    "`auto` run including its warm-up and the embedding selection)."])
    return out


def _master_text(master: dict | None, scenario) -> str:
    if master is None:
        return f"master: `{scenario.master}` (as the scenario asks; engine unknown to harness.engine)"
    text = (f"master: `{master['ordering']}`, {master['comm_divisor']} communication step(s) per "
            f"controller sample ({master['loop']})")
    if "requested" in master:
        r = master["requested"]
        text += (f"; the scenario's master `{r['ordering']}`, comm_divisor {r['comm_divisor']} "
                 f"was not applied: this engine cannot run it")
    return text


def master_of(engine: str, scenario) -> dict | None:
    """The master ``engine`` actually ran ``scenario`` with (:meth:`harness.engine.Engine.master_record`:
    the fmpy-ssp and libcosim engines are Jacobi masters, the reference engine is its own
    sampled loop); None for an engine :data:`harness.engine.ENGINES` does not know."""
    from harness.engine import ENGINES
    e = ENGINES.get(engine)
    return e.master_record(scenario.master, scenario.comm_divisor) if e is not None else None
