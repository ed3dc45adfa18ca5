"""A study (or one solution) as one self-contained HTML page.

``write_report(directory, path)`` gathers what ``dmocc study`` (or ``dmocc solve``) wrote:
the objective, duration and quality tables (from each solution's ``metadata.json``, so any
folder of solutions has them), the physical audit of every solution (run
first where a solution was saved without it), the
figures (made first with :func:`dmocc.plots.plot_directory` if missing) and, per
solution, the meshcat animation of :func:`dmocc.viewer.export_html`, embedded in the page
(``iframe srcdoc``). Everything is inline (figures as data URIs, three.js inside each
animation), so the file opens from disk with no network; a navigation bar leads to each
section and each objective.
"""

from __future__ import annotations

import base64
import html
import json
import time
from pathlib import Path

from dmocc.audit import audit
from dmocc.plots import plot_directory
from dmocc.solution import GraspSolution
from dmocc.study import QUALITY_ROWS
from dmocc.viewer import export_html, motion_from_solution

FIGURES = (("torques", "Joint torques (thesis fig. 5.4)"), ("contact_forces", "Contact forces (fig. 5.5)"),
           ("contact_points", "Contact points (fig. 5.3)"), ("quality", "Grasp quality Q1, Q2 (fig. 5.18)"))
_STYLE = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 0; color: #222; }
nav { position: sticky; top: 0; background: #1b2a4a; padding: 6px 12px; z-index: 5; }
nav a { color: #fff; margin-right: 14px; text-decoration: none; }
main { padding: 0 18px 40px; max-width: 1250px; }
table { border-collapse: collapse; margin: 8px 0 16px; font-size: 13px; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: right; }
th:first-child, td:first-child { text-align: left; }
.fail { color: #b00020; font-weight: 600; } .pass { color: #1b7a2f; font-weight: 600; }
img { max-width: 100%; border: 1px solid #ddd; }
iframe { width: 100%; height: 620px; border: 1px solid #bbb; }
"""


def _solutions(directory: Path) -> dict[str, Path]:
    if (directory / "metadata.json").is_file():
        meta = json.loads((directory / "metadata.json").read_text())
        return {meta["objective"]: directory}
    return {p.name: p for p in sorted(directory.iterdir()) if p.is_dir() and (p / "metadata.json").is_file()}


def _table(head: list[str], rows: list[list]) -> str:
    cells = "".join(f"<th>{html.escape(c)}</th>" for c in head)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(_number(c))}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><tr>{cells}</tr>{body}</table>"


def _study_tables(metas: dict) -> list[tuple[str, str]]:
    """The study tables of ``dmocc study`` (objective cross table, phase durations, grasp
    quality), from the solutions' metadata: (caption, HTML table)."""

    head = [""] + list(metas)
    quality = [[q] + [m["info"].get("quality", {}).get(q) for m in metas.values()] for q in QUALITY_ROWS]
    return [("Objective values of each solution (rows: objective J_i; columns: solution X_j; thesis tables 5.2/5.5)",
             _table(head, [[i] + [m["objectives"].get(i) for m in metas.values()] for i in ("J1", "J2", "J3", "J4")])),
            ("Phase durations (s)", _table(head, [[name] + [m["durations"][k] for m in metas.values()]
                                                  for k, name in enumerate(("T_k reaching", "T_m manipulation"))])),
            ("Grasp quality at the closure node", _table(head, quality) if any(
                any(v is not None for v in row[1:]) for row in quality) else "")]


def _number(value) -> str:
    if value is None:
        return "-"
    try:
        return f"{float(value):.4g}"
    except ValueError:
        return str(value)


def _image(path: Path, alt: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode()
    return f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}"><figcaption>{html.escape(alt)}' \
           "</figcaption></figure>"


def _audit_table(metas: dict[str, dict]) -> str:
    audits = {o: m["info"].get("audit") for o, m in metas.items() if m["info"].get("audit")}
    if not audits:
        return "<p>No audit.</p>"
    names = [c["name"] for c in next(iter(audits.values()))["checks"]]
    head = "<tr><th>check</th>" + "".join(f"<th>{html.escape(o)}</th>" for o in audits) + "</tr>"
    rows = []
    verdicts = "".join(f'<td class="{"pass" if a["passed"] else "fail"}">{"passes" if a["passed"] else "fails"}</td>'
                       for a in audits.values())
    rows.append(f"<tr><td><b>verdict</b></td>{verdicts}</tr>")
    for name in names:
        cells = []
        for a in audits.values():
            c = next((c for c in a["checks"] if c["name"] == name), None)
            if c is None:
                cells.append("<td>-</td>")
            else:
                cells.append(f'<td class="{"" if c["passed"] else "fail"}" title="{html.escape(str(c["where"]))}">'
                             f'{c["value"]:.3g} / {c["limit"]:.3g}</td>')
        rows.append(f"<tr><td>{html.escape(name)}</td>{''.join(cells)}</tr>")
    return f"<table>{head}{''.join(rows)}</table><p>value / limit per check (the audit's units; hover for where).</p>"


def write_report(directory: str | Path, path: str | Path, animations: bool = True, echo=print) -> int:
    """Write the report of a study or solution ``directory`` to ``path``; returns its size
    in bytes."""

    directory = Path(directory)
    solutions = _solutions(directory)
    if not solutions:
        raise ValueError(f"{directory} holds no saved solution (metadata.json) nor a study of them")
    single = (directory / "metadata.json").is_file()
    if not (directory / "torques.png").is_file():
        echo(f"drawing the figures of {directory} ...")
        plot_directory(directory)
    metas = {o: json.loads((p / "metadata.json").read_text()) for o, p in solutions.items()}
    for o, p in solutions.items():  # solutions saved without their audit (dmocc solve writes it)
        if not metas[o]["info"].get("audit"):
            echo(f"auditing {o} ...")
            metas[o]["info"]["audit"] = audit(GraspSolution.load(p)).to_dict()
    first = next(iter(metas.values()))
    title = f"{first['scenario']}: " + (f"solution {first['objective']}" if single else "study")
    nav = ['<a href="#summary">summary</a>', '<a href="#audit">audit</a>', '<a href="#figures">figures</a>']
    nav += [f'<a href="#{o}">{html.escape(o)}</a>' for o in solutions]
    parts = [f"<h1>{html.escape(title)}</h1>",
             f"<p>{html.escape(str(directory))}; written {time.strftime('%Y-%m-%d %H:%M')} by dmocc report; "
             f"versions {html.escape(json.dumps(first['info'].get('versions', {})))}</p>",
             '<section id="summary"><h2>Summary</h2><table><tr><th>solution</th><th>status</th><th>iterations</th>'
             "<th>solve time (s)</th><th>T_k (s)</th><th>T_m (s)</th></tr>"]
    for o, m in metas.items():
        parts.append(f"<tr><td>{html.escape(o)}</td><td>{html.escape(m['status'])}</td><td>{m['iterations']}</td>"
                     f"<td>{m['solve_time']:.1f}</td><td>{m['durations'][0]:.3f}</td><td>{m['durations'][1]:.3f}</td></tr>")
    parts.append("</table>")
    for caption, table in _study_tables(metas):
        if table:
            parts += [f"<h3>{caption}</h3>", table]
    parts += ["</section>", '<section id="audit"><h2>Physical audit</h2>', _audit_table(metas), "</section>",
              '<section id="figures"><h2>Figures</h2>']
    parts += [_image(directory / f"{name}.png", caption) for name, caption in FIGURES
              if (directory / f"{name}.png").is_file()]
    parts.append("</section>")
    for k, (o, p) in enumerate(solutions.items(), 1):
        parts.append(f'<section id="{html.escape(o)}"><h2>{html.escape(o)}: {html.escape(metas[o]["status"])}</h2>')
        report = metas[o]["info"].get("audit")
        if report:
            verdict = "passes" if report["passed"] else "fails: " + ", ".join(report["failed"])
            parts.append(f'<p>Audit: <span class="{"pass" if report["passed"] else "fail"}">{html.escape(verdict)}'
                         "</span></p>")
        if (p / "snapshot.png").is_file():
            parts.append(_image(p / "snapshot.png", f"{o}: postures at the start, at closure and at the end"))
        if animations:
            echo(f"[{k}/{len(solutions)}] animation of {o} ...")
            tmp = p / ".report-animation.html"
            try:
                export_html(motion_from_solution(GraspSolution.load(p)), tmp)
                page = tmp.read_text()
            finally:
                tmp.unlink(missing_ok=True)
            parts.append(f'<iframe title="animation of {html.escape(o)}" srcdoc="{html.escape(page, quote=True)}">'
                         "</iframe>")
        parts.append("</section>")
    text = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{_STYLE}</style></head><body><nav>{''.join(nav)}</nav><main>{''.join(parts)}</main></body></html>")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path.stat().st_size
