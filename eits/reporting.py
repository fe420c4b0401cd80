"""Notebook reports: run a py:percent notebook with papermill, render offline HTML.

``run_notebook`` converts the jupytext notebook with the ``eits`` kernel, executes it
with papermill and the given parameters, and writes self-contained HTML (images
embedded, code hidden, no script, style or font from the network). A failing cell
raises :class:`ReportError` naming the notebook and the cell; no HTML is written then.

Size: running a notebook, the offline HTML, the index page and publishing a report are
one path from a processed result to a folder a person opens.
"""

from __future__ import annotations

import ast
import datetime as _dt
import os
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from eits import __version__

REPO_ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = REPO_ROOT / "notebooks"
KERNEL = "eits"


class ReportError(RuntimeError):
    """A notebook failed; the message names the notebook and the cell."""


def git_commit() -> str:
    """The repository's commit (with ``+dirty`` for uncommitted changes), or "unknown"."""
    try:
        sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO_ROOT,
                             capture_output=True, text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=REPO_ROOT, capture_output=True, text=True, timeout=10).stdout
        return sha + ("+dirty" if dirty.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def provenance(parameters: dict, inputs: dict[str, str] | None = None, *,
               result=None) -> pd.DataFrame:
    """The provenance table every report page shows: version, commit, parameters, inputs.

    With ``result`` (a :class:`eits.pipeline.Processed`) the page also shows the key of
    the processed result it reads and that result's input checksums.
    """
    rows = [("eits version", __version__), ("git commit", git_commit()),
            ("run at", _dt.datetime.now().replace(microsecond=0).isoformat())]
    if result is not None:
        rows.append(("processed result (cache key)", result.key))
        inputs = {**result.inputs, **(inputs or {})}
    rows += [(f"parameter: {k}", str(v)) for k, v in parameters.items()]
    for name, sha in (inputs or {}).items():
        rows.append((f"input sha256: {name}", sha))
    return pd.DataFrame(rows, columns=["item", "value"]).set_index("item")


class _Shown:
    """A value for an f-string on a page: None (not computable) shows as "n/a"."""

    def __init__(self, value):
        self.value = value

    def __format__(self, spec: str) -> str:
        return "n/a" if self.value is None else format(self.value, spec)

    def __str__(self) -> str:
        return "n/a" if self.value is None else str(self.value)


class Shown(dict):
    """A summary dict whose values format None as "n/a" (``f"{s['x']:.1f}"`` never fails)."""

    def __getitem__(self, key):
        return _Shown(super().__getitem__(key))


def periods_note(res) -> str:
    """Where the still periods of a result come from and where the review copy is, as an
    HTML paragraph (not Markdown: text from data between tags would still be read as
    Markdown links); every value from data escaped."""
    from eits.safehtml import code, esc

    info = res.qc.get("periods", {})
    if info.get("reviewed_file"):
        return (f"<p>These are the reviewed periods of {code(info['reviewed_file'])} (registry "
                f"<code>periods_file</code>), used as given: {esc(info['used'])} periods.</p>")
    faulty = (f", {esc(info['faulty'])} touching a sensor fault" if info.get("faulty") else "")
    return (f"<p>{esc(info.get('detected', '?'))} periods detected; "
            f"{esc(info.get('too_short', 0))} shorter than the minimum and "
            f"{esc(info.get('rejected', 0))} inconsistent with their neighbours (slow turns)"
            f"{faulty} were left out: {esc(info.get('used', len(res.periods)))} used (trimming "
            "may split a period in two). They are written to "
            f"{code(f'data/interim/{res.patient.id}/periods_for_review.csv')}; copy the file "
            "outside <code>data/interim</code>, edit it, and set the registry's "
            "<code>periods_file</code> to use the reviewed periods instead.</p>")


def make_offline(html: str) -> str:
    """A static page: sanitised (:func:`eits.safehtml.sanitise_page`: no script, event
    handler or script URL, no frame, object or form, nothing from the network) under a
    Content-Security-Policy that forbids script.

    The reports hold text, tables and embedded PNG figures, so nothing needs a script
    (nbconvert's template would otherwise load MathJax and mermaid from a CDN).
    """
    from eits.safehtml import sanitise_page

    return sanitise_page(html)


def notebook_path(name: str) -> Path:
    """``notebooks/<name>.py`` for a notebook name; anything else (a path, an unknown
    name) raises :class:`ReportError` listing the notebooks."""
    names = sorted(f.stem for f in NOTEBOOKS.glob("[0-9][0-9]_*.py"))
    if name not in names:
        raise ReportError(f"no notebook '{name}'; the notebooks are: {', '.join(names)}")
    return NOTEBOOKS / f"{name}.py"


def notebook_parameters(nb) -> dict:
    """The parameters a notebook declares (its cell tagged ``parameters``), name -> default."""
    import papermill as pm

    with tempfile.TemporaryDirectory() as tmp:
        import nbformat

        path = Path(tmp) / "nb.ipynb"
        nbformat.write(nb, path)
        out = {}
        for k, v in pm.inspect_notebook(str(path)).items():
            try:
                out[k] = ast.literal_eval(v["default"])
            except (ValueError, SyntaxError):
                out[k] = v["default"]
        return out


def _typed(name: str, value, default):
    """A command-line string converted to the type of the parameter's default."""
    if not isinstance(value, str) or isinstance(default, str) or default is None:
        return value
    if isinstance(default, bool):
        low = value.strip().lower()
        if low in ("true", "1", "yes"):
            return True
        if low in ("false", "0", "no"):
            return False
        raise ReportError(f"parameter {name}={value!r}: expected True or False")
    try:
        return type(default)(value)
    except (TypeError, ValueError):
        raise ReportError(f"parameter {name}={value!r}: expected a "
                          f"{type(default).__name__}") from None


def without_paths(html: str) -> str:
    """The page with the absolute paths of the repository and the study folder made
    relative (privacy: an absolute path names the machine's user)."""
    from eits.config import ConfigError, load_registry

    roots = {str(REPO_ROOT)}
    try:
        roots.add(str(load_registry(check_files=False).root))
    except ConfigError:
        pass
    for root in sorted(roots, key=len, reverse=True):
        html = html.replace(root + os.sep, "").replace(root, ".")
    return html


def run_notebook(name: str, parameters: dict, out_html: str | os.PathLike, *,
                 keep_ipynb: str | os.PathLike | None = None,
                 timings: dict | None = None, owned: str | None = None) -> float:
    """Execute ``notebooks/<name>.py`` with ``parameters`` and write ``out_html`` atomically.

    A parameter the notebook does not declare is an error (nothing runs). Returns the run
    time in seconds; ``timings`` (a dict), if given, receives its parts: ``execute_s``
    (kernel start and cells) and ``html_s`` (the HTML export). ``owned``: the manifest
    group the page is recorded in (:func:`eits.fsutil.atomic_path`; a report's pages).
    Raises :class:`ReportError` if a cell fails; nothing is written then.
    """
    import jupytext
    import nbformat
    import papermill as pm
    from nbconvert import HTMLExporter

    from eits import fsutil

    src = notebook_path(name)
    nb = jupytext.read(src)
    declared = notebook_parameters(nb)
    unknown = sorted(set(parameters) - set(declared))
    if unknown:
        raise ReportError(f"notebook {name} has no parameter(s) {', '.join(unknown)}; its "
                          f"parameters: {', '.join(declared) or 'none'}")
    parameters = {k: _typed(k, v, declared[k]) for k, v in parameters.items()}
    out_html = Path(out_html)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        nb.metadata["kernelspec"] = {"name": KERNEL, "display_name": "Python (eits)",
                                     "language": "python"}
        in_nb = Path(tmp) / f"{name}.ipynb"
        out_nb = Path(tmp) / f"{name}.out.ipynb"
        nbformat.write(nb, in_nb)
        try:
            # no cwd: papermill would chdir the whole process, and three pages run at once
            # (the kernel starts in this process's folder; every path it gets is absolute)
            pm.execute_notebook(str(in_nb), str(out_nb), parameters=parameters,
                                kernel_name=KERNEL, progress_bar=False,
                                log_output=False,
                                # the kernel's own log (its loopback-TCP notice, the
                                # interrupt of a slow shutdown) is not for the reader; a
                                # failing cell or a dead kernel is raised here all the same
                                extra_arguments=["--IPKernelApp.log_level=CRITICAL"])
        except pm.PapermillExecutionError as exc:
            raise ReportError(
                f"notebook {src.name} failed in cell {exc.exec_count} ({exc.ename}: "
                f"{exc.evalue}); no report written"
            ) from None
        t_export = time.perf_counter()
        executed = nbformat.read(out_nb, as_version=4)
        for cell in executed.cells:  # library noise on stderr is not for the reader; the
            # warnings that matter are shown by the notebooks themselves
            if cell.get("outputs"):
                cell.outputs = [o for o in cell.outputs
                                if not (o.get("output_type") == "stream"
                                        and o.get("name") == "stderr")]
        exporter = HTMLExporter(template_name="lab", exclude_input=True, embed_images=True)
        exporter.exclude_input_prompt = True
        exporter.exclude_output_prompt = True
        body, _ = exporter.from_notebook_node(executed)
        if "@media print" not in body:  # every page prints (A4 and Letter)
            body = body.replace("</head>", f"<style>{print_css()}</style></head>", 1)
        fsutil.write_text(out_html, make_offline(without_paths(body)), owned=owned)
        if keep_ipynb:
            fsutil.write_text(keep_ipynb, nbformat.writes(executed))
    t1 = time.perf_counter()
    if timings is not None:
        timings.update(execute_s=t_export - t0, html_s=t1 - t_export)
    return t1 - t0


# =========================================================================== patient reports
PATIENT_NOTEBOOKS = ("02_stationary_periods", "03_drift_correction", "04_head_posture")
#: The page that shows the model comparison and the bench recordings.
DRIFT_PAGE = "03_drift_correction"
TITLES = {"02_stationary_periods": "Still periods", "03_drift_correction": "Drift correction",
          "04_head_posture": "Head posture"}

_PRINT_CSS = """@media print{@page{size:auto;margin:12mm}
body{max-width:none!important;margin:0!important;font-size:10pt}
h1,h2,h3,h4{break-after:avoid;page-break-after:avoid}
.jp-MarkdownCell{break-after:avoid;page-break-after:avoid}
img,svg,tr,.jp-OutputArea-child,.keep{break-inside:avoid;page-break-inside:avoid}
img{max-width:100%!important;height:auto!important}
table{font-size:7.5pt;max-width:100%!important;width:auto!important}
td,th{padding:.1em .35em!important;white-space:normal!important}
*{overflow:visible!important;max-height:none!important}
.jp-OutputArea-output,.jp-RenderedHTMLCommon,.jp-Cell,.jp-Notebook{overflow:visible!important;
padding:0!important}
a{color:inherit;text-decoration:none}.noprint{display:none}
.warn,.sim{border:1px solid #888}}"""

_CSS = """body{font-family:sans-serif;max-width:62em;margin:2em auto;color:#222;line-height:1.35}
table{border-collapse:collapse;margin:.4em 0}td,th{padding:.25em .8em;
border-bottom:1px solid #ddd;text-align:left;vertical-align:top}th{background:#f3f3f3}
td.num{text-align:right}.warn{background:#fff3cd;padding:.5em;margin:.3em 0}
.sim{background:#e8f0fe;border-left:.4em solid #3d5a80;padding:.5em .8em;margin:.5em 0;
font-weight:bold}.big{font-size:1.6em;font-weight:bold}.read{font-size:1.1em;margin:.4em 0}
.two{display:flex;gap:1.5em;align-items:flex-start;flex-wrap:wrap}.small{font-size:.85em;
color:#555}.prov td,.prov th{font-size:.72em;padding:.1em .4em}
""" + _PRINT_CSS


def print_css() -> str:
    """The print style of every page (A4 and Letter): headings kept with what follows, no
    figure or table row split, wide tables shrunk to the page, no scrollbars printed. For
    the notebook pages: ``"<style>" + print_css() + "</style>"`` in the page's HTML."""
    return _PRINT_CSS


def page_header(entry) -> str:
    """The HTML a notebook page shows first: the print style and, for a simulated
    recording, the "SIMULATED" note (:func:`eits.wording.simulated_note`)."""
    import html

    from eits.wording import simulated_note

    note = simulated_note(entry)
    return (f"<style>{_PRINT_CSS}\n.sim{{background:#e8f0fe;border-left:.4em solid #3d5a80;"
            f"padding:.5em .8em;margin:.5em 0;font-weight:bold}}</style>"
            + (f'<div class="sim">{html.escape(note)}</div>' if note else ""))


def _table(rows, *, header=None, cls: str = "") -> str:
    """An HTML table of (item, value, ...) rows (escaped); ``header`` names the columns. A
    DataFrame is shown with its index as the first column."""
    import html

    if isinstance(rows, pd.DataFrame):
        df = rows
        header = [df.index.name or "", *map(str, df.columns)]
        rows = [(i, *r) for i, r in zip(df.index, df.itertuples(index=False), strict=True)]
    c = f' class="{cls}"' if cls else ""
    head = ("<tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in header) + "</tr>"
            if header else "")

    def cell(v, first):
        if isinstance(v, bool | np.bool_) or str(v) in ("True", "False"):
            v = "yes" if str(v) == "True" else "no"
        if first:
            return f"<th>{html.escape(str(v))}</th>"
        num = header is not None and isinstance(v, int | float | np.integer | np.floating)
        text = f"{v:g}" if isinstance(v, float | np.floating) else str(v)
        return f'<td class="num">{html.escape(text)}</td>' if num else \
            f"<td>{html.escape(text)}</td>"

    body = "".join("<tr>" + "".join(cell(v, i == 0) for i, v in enumerate(r)) + "</tr>"
                   for r in rows)
    return f"<table{c}>{head}{body}</table>"


def html_table(rows, header=None) -> str:
    """(item, value, ...) rows or a DataFrame as a plain HTML table (for notebook pages)."""
    return _table(rows, header=header)


def _png(fig, dpi: int = 90) -> str:
    """A figure as an embedded PNG data URI (the figure is closed)."""
    import base64
    import io

    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def _short(sha: str) -> str:
    return sha[:16] if isinstance(sha, str) and len(sha) > 16 else str(sha)


def build_index(res, summary: dict, links: dict[str, str], run_s: float, *,
                sensor_report: str | None = None, top_episodes: int = 8) -> str:
    """The report's index.html, the page a clinician opens (read in a minute).

    From the top: the patient facts (simulated or not, operated eye, end of surgery, the
    removal and where it comes from), the headline figure, warnings; where the head
    pointed (the gravity-form sector plot in % of worn time, a sentence reading it, the
    graft-support table of the operated eye); when it strayed (the longest deviation
    episodes); the 24 h timeline; the compliance figures and data quality; links to every
    page and to the sensor's calibration report; a short provenance.

    Parameters
    ----------
    res : Processed
    summary : dict  (:meth:`eits.pipeline.Processed.summary`)
    links : dict  page title -> file name (relative to the index)
    run_s : float  the report's run time, s
    sensor_report : str, optional
        Link to the sensor's calibration report (default ``../sensors/<device id>.html``,
        written by ``make calibration``).
    top_episodes : int
        How many of the longest deviation episodes to list.
    """
    import html

    from eits import plots, wording

    ep = res.posture()
    s = Shown(summary)
    entry = res.patient
    esc = html.escape
    facts = wording.patient_facts(entry, ep)
    sim = wording.simulated_note(entry)
    d_all = ep.window("all")
    sector_img = _png(plots.sector_plot(
        d_all["direction_deg"], d_all["tilt_deg"], absolute=True, sectors=ep.params.sectors,
        rings_deg=ep.params.rings_deg, title=plots.window_title(ep, "all", d_all)))
    reading = wording.sector_reading(ep)
    graft = wording.graft_table(ep, eye=getattr(entry, "operated_eye", None))
    graft_html = (_table(graft) if graft is not None else
                  "<p>Operated eye not in the registry (<code>operated_eye</code>): no graft "
                  "table.</p>")
    eps = wording.episodes_table(ep, longest=top_episodes)
    eps_html = (_table(eps) if len(eps) else "<p>No deviation episode.</p>")
    timeline = _png(plots.tilt_timeline(ep), dpi=80)
    head = [
        (f"within {s['headline_deg']:g} deg of supine, all", f"{s['compliance_all_pct']:.1f} %"),
        ("first 3 h", f"{s['compliance_first_pct']:.1f} %"),
        ("hours 3-24", f"{s['compliance_rest_pct']:.1f} %"),
        ("day / night", f"{s['compliance_day_pct']:.1f} % / {s['compliance_night_pct']:.1f} %"),
        ("deviation episodes (>= 1 min)", f"{s['episodes']}, {s['episodes_total_min']:.0f} min "
                                          f"in total, longest {s['episodes_longest_min']:.1f} min"),
        ("hours with > 10 min upright", s["upright_hours_flagged"]),
        ("median tilt", f"{s['tilt_median_deg']:.1f} deg"),
        ("position shifts per hour", f"{s['position_shifts_per_h']:.1f}"),
    ]
    qc = res.qc
    clipped_acc = sum(qc.get("clipped_acc") or [0])
    clipped_gyr = sum(qc.get("clipped_gyr") or [0])
    quality = [
        ("recorded", f"{s['hours_recorded']:.1f} h at {qc.get('fs_hz', 0):.2f} Hz"),
        ("worn and counted", f"{s['worn_h']:.1f} h (before surgery {s['before_surgery_h']:.1f} h,"
                             f" after removal {s['after_removal_h']:.1f} h, off the head "
                             f"{s['off_head_h']:.1f} h, excluded {s['excluded_h']:.2f} h)"),
        ("gaps", f"{len(res.gaps)} ({res.gaps['duration_s'].clip(lower=0).sum():.1f} s)"),
        ("skipped blocks", qc.get("n_blocks_skipped", 0)),
        ("clipped samples (acc / gyro)", f"{clipped_acc} / {clipped_gyr}"),
        ("sensor faults (excluded)", summary.get("faults") or "none"),
        ("counted as worn, for review", f"{s['wear_review_min']:.0f} min in "
                                        f"{s['wear_review_stretches']} stretch(es)"),
        ("probably off the head", f"{s['off_head_min']:.0f} min in {s['off_head_spells']} "
                                  "spell(s)"),
        ("sensor calibration", "applied" if qc.get("calibrated") else "NONE"),
        ("drift model", qc.get("drift_model")),
    ]
    device = qc.get("device_id") or entry.sensor
    sensor_report = sensor_report or f"../sensors/{device}.html"
    all_links = {**links, f"Sensor {device}: calibration report": sensor_report}
    link_html = "<ul>" + "".join(f'<li><a href="{esc(f)}">{esc(t)}</a></li>'
                                 for t, f in all_links.items()) + "</ul>"
    prov = [("eits version", __version__), ("git commit", git_commit()),
            ("processed result (cache key)", res.key), ("report run time", f"{run_s:.1f} s"),
            ("generated", _dt.datetime.now().replace(microsecond=0).isoformat())]
    prov += [(f"input sha256: {k}", _short(v)) for k, v in res.inputs.items()]
    warn = "".join(f'<div class="warn">warning: {esc(w)}</div>'
                   for w in [*res.warnings, *ep.warnings])
    rows = res.run_params.rows()
    third = -(-len(rows) // 3)
    params_html = "".join(_table(rows[k:k + third], header=["parameter", "value"], cls="prov")
                          for k in range(0, len(rows), third))
    sim_html = f'<div class="sim">{esc(sim)}</div>' if sim else ""
    title = f"EITS head-posture report: {esc(entry.id)}" + (" (simulated)" if sim else "")
    from eits.safehtml import sanitise_page

    return sanitise_page(f"""<!DOCTYPE html><html><head><meta charset="utf-8">
<title>{title}</title><style>{_CSS}</style></head><body>
<h1>{title}</h1>{sim_html}{_table(facts)}
<p class="big">{s['compliance_all_pct']:.1f} % of {s['worn_h']:.1f} h worn within
{s['headline_deg']:g} deg of supine</p>
{warn}<h2>Where the head pointed</h2>
<p class="read">{esc(reading)}</p>
<div class="two keep"><img alt="sector plot, gravity form, % of worn time" src="{sector_img}"
 style="width:24em;max-width:100%">
<div><h3>Graft support, {esc(str(getattr(entry, 'operated_eye', None) or 'unknown'))} eye</h3>
<p class="small">The air bubble rises to the highest point of the anterior chamber; the lowest
part of the graft is unsupported. Time each graft quadrant was unsupported by the bubble.</p>
{graft_html}</div></div>
<p class="small">Sector plot (gravity form): rings are the tilt from supine (&lt; 30, 30-60,
60-90, &gt; 90 deg); the twelve sectors the direction of tilt, named by the lowest side of
the head (chin down = head forward, as when sitting up). Each cell: % of the worn time.</p>
<section class="keep"><h2>When it strayed</h2>
<p>{s['episodes']} deviation episodes (beyond {s['headline_deg']:g} deg for 1 min or more),
{s['episodes_total_min']:.0f} min in total; the longest
{len(eps)}, longest first:</p>
{eps_html}</section>
<section class="keep"><h2>Tilt over 24 hours</h2>
<img alt="tilt timeline" src="{timeline}" width="100%"></section>
<section class="keep"><h2>Headline figures</h2>{_table(head)}</section>
<section class="keep"><h2>Data quality</h2>{_table(quality)}</section>
<section class="keep"><h2>Pages</h2>{link_html}</section>
<section class="keep"><h2>Provenance</h2>{_table(prov, cls="prov")}</section>
<h3>Parameters</h3><div class="two">{params_html}</div>
</body></html>""", title=html.unescape(title))


MARKER = ".eits-report"
#: Name of the study folder inside the reports folder (no patient may have this id).
STUDY_DIR = "study"
#: The manifest group of the files a report run writes (every one of them, pages,
#: exports, summary, marker): the only files a report run replaces or deletes.
OWNED = "report"


def _json_safe(x):
    """NaN and infinities -> None, numpy scalars -> Python, recursively (valid JSON)."""
    from eits.posture import json_safe

    return json_safe(x)


def publish(partial: Path, final: Path, out_root: Path) -> None:
    """Put the complete report folder ``partial`` in place of ``final``.

    The old report is renamed aside, the new one renamed in, then the old one's files that
    its manifest says a report run wrote (unchanged since, :func:`eits.fsutil.remove_owned`)
    are deleted; anything else in the old folder (a person's file, or one of ours a person
    edited) is moved into the new one, under its own name or, when the new report has a
    file of that name, as ``kept-<name>``. An interruption between the two renames leaves
    the old report in ``.<id>.old-*``, which the next run restores.
    """
    import contextlib

    from eits import fsutil

    fsutil.ensure_inside(partial, out_root, "report")
    fsutil.ensure_inside(final, out_root, "report")
    old = None
    if final.exists() or final.is_symlink():
        if not final.is_dir() or final.is_symlink():
            raise fsutil.SafetyError(f"{final} is not a report folder; move it away")
        old = Path(tempfile.mkdtemp(prefix=f".{final.name}.old-", dir=out_root))
        old.rmdir()
        os.replace(final, old)
    os.replace(partial, final)
    if old is not None:
        _keep_the_rest(old, final, out_root)
        with contextlib.suppress(OSError):
            old.rmdir()


def _keep_the_rest(old: Path, final: Path, out_root: Path) -> None:
    """Delete the old folder's own files (manifest), move everything else into ``final``."""
    from eits import fsutil

    fsutil.remove_owned(old, out_root)
    for f in sorted(old.iterdir()):  # not ours: keep it, in the new report folder
        target = final / f.name
        n = 0
        while target.exists() or target.is_symlink():
            n += 1
            target = final / (f"kept-{f.name}" if n == 1 else f"kept{n}-{f.name}")
        os.replace(f, target)


def _temporary(out_root: Path, patient_id: str, kind: str) -> list[Path]:
    """The temporary folders ``.<id>.<kind>-XXXXXXXX`` of this patient's runs (mkdtemp's
    eight characters exactly: the id ``a`` never takes those of ``a.partial-x``)."""
    import re

    name = re.compile(rf"\.{re.escape(patient_id)}\.{kind}-[a-z0-9_]{{8}}")
    return [d for d in out_root.glob(f".{patient_id}.{kind}-*") if name.fullmatch(d.name)]


def _recover(out_root: Path, patient_id: str) -> None:
    """Clean up after an interrupted run: restore an old report renamed aside (a real
    folder only, never a symlink), and delete the files of unfinished temporary folders
    that their manifests say a report run wrote; a person's file there is moved into the
    report folder."""
    import contextlib

    from eits import fsutil

    final = out_root / patient_id
    olds = sorted(d for d in _temporary(out_root, patient_id, "old")
                  if d.is_dir() and not d.is_symlink())
    if not (final.exists() or final.is_symlink()) and olds:
        os.replace(olds.pop(), final)
    for d in [*olds, *_temporary(out_root, patient_id, "partial")]:
        if d.is_dir() and not d.is_symlink():
            fsutil.remove_owned(d, out_root)
            if d.name.startswith(f".{patient_id}.old-") and final.is_dir() \
                    and not final.is_symlink():
                _keep_the_rest(d, final, out_root)
            with contextlib.suppress(OSError):
                d.rmdir()


def is_current(folder: Path, rkey: str) -> bool:
    """Whether the published report in ``folder`` is of report key ``rkey`` and whole: its
    marker names the key, and every page, the summary and the exports the manifest lists
    are there with the content the report run wrote."""
    from eits import exports, fsutil

    if not folder.is_dir() or folder.is_symlink():
        return False
    listed = fsutil.owned_files(folder)
    need = {"index.html", "summary.json", MARKER, *(f"{n}.html" for n in PATIENT_NOTEBOOKS),
            *exports.EXPORT_FILES}
    if not need <= set(listed) or fsutil.changed_owned(folder, group=OWNED):
        return False
    try:
        return f"report {rkey}" in (folder / MARKER).read_text()
    except OSError:
        return False


def _import_page_libraries() -> None:
    """Import what the page threads and the index's figures import (IPython through
    papermill and nbconvert, pyplot), here in the calling thread and before the threads
    start: two threads importing IPython at once see it half initialised
    (``AttributeError: partially initialized module 'IPython'``), as pyplot looks at a
    loaded IPython when it makes its first figure."""
    import IPython  # noqa: F401
    import jupytext  # noqa: F401
    import matplotlib.pyplot  # noqa: F401
    import nbconvert  # noqa: F401
    import nbformat  # noqa: F401
    import papermill  # noqa: F401
    from nbconvert import HTMLExporter  # noqa: F401


def report_key(res, bench_keys=()) -> str:
    """What a published report depends on beyond the processed result's key (which holds
    the inputs, parameters and the package's code): the notebooks' sources and the bench
    recordings' results it shows (``bench_keys``: :func:`eits.compare.bench_status` keys,
    so a changed bench recording, calibration or reference period makes it stale)."""
    from eits.fsutil import file_sha256
    from eits.store import stage_key

    return stage_key("report", result=res.key, benches=list(bench_keys),
                     notebooks=[file_sha256(notebook_path(n)) for n in PATIENT_NOTEBOOKS])


def _bench_all(bench_ids, registry_path: str, params) -> dict[str, float]:
    """Scores and figures of each bench recording (stored); their times (the report's
    breakdown). Runs in a worker process of the report (:mod:`eits.workers`)."""
    from eits import compare
    from eits.config import load_registry

    registry = load_registry(registry_path, check_files=False)
    times = {}
    for b in bench_ids:
        t0 = time.perf_counter()
        compare.bench_scores(b, registry=registry, params=params)
        compare.bench_figures(b, registry=registry, params=params)
        times[f"bench {b} (worker process)"] = time.perf_counter() - t0
    return times


def build_patient_report(patient_id: str, out_root: str | os.PathLike | None = None,
                         *, registry=None, params=None,
                         force: bool = False) -> Path:
    """Process a patient once and write ``<out_root>/<id>/``: notebooks 02-04 and an index.

    The id is checked (:func:`eits.config.check_id`) and looked up in the registry before
    anything is written. One run per patient at a time (a lock). The pipeline and the model
    comparison run once, here; every page reads that one cached result by its key. The
    report is assembled in a temporary folder of its own and published only when every
    page succeeded (:func:`publish`): a failure or Ctrl-C leaves the previous report as it
    was. A published report of the same processed result, code and notebooks is current:
    it is kept as it is unless ``force`` (``eits report --force``).
    ``params`` (:class:`eits.params.PipelineParams`) reach every step and page: the
    pages read the result of exactly these parameters by its key. Raises
    :class:`ReportError` naming the failing cell; a report of the same patient running
    in another process, with :class:`eits.fsutil.Busy` (never waited for).
    """
    import json
    from concurrent.futures import ThreadPoolExecutor

    from eits import compare, exports, fsutil, pipeline, posture, workers
    from eits.config import check_id, load_registry

    t0 = time.perf_counter()
    check_id(patient_id, "patient")
    if patient_id == STUDY_DIR:
        raise ReportError(f"'{STUDY_DIR}' is the study folder reports/{STUDY_DIR}/, not a "
                          "patient: run `eits study` for it")
    # another patient's missing file does not stop this one's report (the study's rows)
    reg = registry or load_registry(check_files=False)
    entry = reg.patient(patient_id)  # an unknown id stops here, before anything is touched
    for key in ("recording", "periods_file", "truth"):
        f = getattr(entry, key, None)
        if f is not None and not Path(f).is_file():
            from eits.config import ConfigError

            raise ConfigError(f"{reg.relative(reg.path)}: [patients.{patient_id}].{key}: "
                              f"file {reg.relative(f)} does not exist or is not a file")
    out_root = Path(out_root).absolute() if out_root else reg.root / "reports"
    fsutil.refuse_raw(out_root, reg.root / "data" / "raw", "report folder")
    final = out_root / patient_id
    fsutil.ensure_inside(final, out_root, "report")
    fsutil.refuse_reserved(final, reg.root, f"the report of {patient_id}")
    out_root.mkdir(parents=True, exist_ok=True)  # after the checks: nothing made if refused
    times: dict[str, float] = {}
    with fsutil.exclusive(out_root / f".{patient_id}.lock", f"a report of patient {patient_id}"), \
            fsutil.hashes_remembered():
        _recover(out_root, patient_id)
        partial = Path(tempfile.mkdtemp(prefix=f".{patient_id}.partial-", dir=out_root))
        os.chmod(partial, 0o777 & ~fsutil._umask())  # mkdtemp's folder is private (0700)
        try:
            from eits.params import PipelineParams

            run_params = (params or PipelineParams()).for_patient(entry)
            bench_ids = compare.benches_for(entry, reg)
            status = {b: compare.bench_status(b, registry=reg, params=run_params)
                      for b in bench_ids}
            bench_keys = [key for key, _ in status.values()]
            todo = [b for b, (_, cached) in status.items() if not cached]
            truth = entry.truth or None  # its file: loaded only to compute the comparison
            sha = fsutil.file_sha256(entry.recording)
            res = None
            if pipeline.is_cached(patient_id, registry=reg, params=params,
                                  recording_sha256=sha):
                res = pipeline.process(patient_id, registry=reg, params=params,
                                       recording_sha256=sha)
            if res is not None and not force and is_current(final, report_key(res,
                                                                              bench_keys)):
                # nothing changed: the published report is of this very result and code,
                # and whole
                fsutil.remove_owned(partial, out_root, rmdir=True)
                times["processing"] = times["total"] = time.perf_counter() - t0
                build_patient_report.last_timings = {**times, "report is current": 0.0}
                return final
            _import_page_libraries()  # before the page threads (no import race)
            parts: dict[str, dict] = {n: {} for n in PATIENT_NOTEBOOKS}
            futures = {}
            # compute, then render: each page starts once the results it reads are stored
            # (pages 02 and 04 read the processed result, page 03 the comparison and the
            # bench recordings too); the sensor's bench recordings, which do not depend on
            # the patient, are computed in a worker process beside the patient's stages
            with workers.process_pool(1) as bench_pool, \
                    ThreadPoolExecutor(max_workers=len(PATIENT_NOTEBOOKS)) as pages:
                bench = (bench_pool.submit(_bench_all, todo, str(reg.path), run_params)
                         if todo else None)
                if res is None or not compare.is_cached(res, truth=truth):
                    res = pipeline.process(patient_id, registry=reg, params=params,
                                           keep_arrays=True, recording_sha256=sha)
                times["processing"] = time.perf_counter() - t0
                nb_params = {"patient": patient_id, "key": res.key,
                             "registry": str(reg.path)}

                def page(name):
                    futures[name] = pages.submit(run_notebook, name, nb_params,
                                                 partial / f"{name}.html",
                                                 timings=parts[name], owned=OWNED)

                for name in PATIENT_NOTEBOOKS:
                    if name != DRIFT_PAGE:
                        page(name)
                t1 = time.perf_counter()
                compare.comparison(res, truth=truth, registry=reg)
                compare.first_hours_sectors(res)  # (and the first 3 h)
                times["comparison"] = time.perf_counter() - t1
                res.recording = res.q_head = res.gyr_uncorrected = None  # free 24 h
                if bench is not None:
                    times.update(bench.result())
                page(DRIFT_PAGE)
                ep = res.posture()  # the index and the exports, while the pages run
                summary = posture.summary(ep, res.qc, gaps=res.gaps)
                exports.write_exports(res, partial, ep=ep, owned=OWNED)  # R, SPSS
                links = {TITLES[n]: f"{n}.html" for n in PATIENT_NOTEBOOKS}
                for name in PATIENT_NOTEBOOKS:
                    futures[name].result()
                    times[f"notebook {name} (cells)"] = parts[name]["execute_s"]
                    times[f"notebook {name} (HTML export)"] = parts[name]["html_s"]
            rkey = report_key(res, bench_keys)
            run_s = time.perf_counter() - t0
            index = build_index(res, summary, links, run_s)
            fsutil.write_text(partial / "index.html", index, owned=OWNED)
            fsutil.write_text(partial / "summary.json", json.dumps(_json_safe(
                {"patient": patient_id, "key": res.key, **summary,
                 "processing_s": times["processing"], "report_s": run_s}),
                indent=1, allow_nan=False), owned=OWNED)
            fsutil.write_text(partial / MARKER, f"eits report of {patient_id}, key {res.key}, "
                                                f"report {rkey}\n", owned=OWNED)
            publish(partial, final, out_root)
        except BaseException:
            fsutil.remove_owned(partial, out_root, rmdir=True)
            raise
    times["total"] = time.perf_counter() - t0
    build_patient_report.last_timings = times
    return final
