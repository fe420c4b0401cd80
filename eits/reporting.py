"""Notebook reports: run a py:percent notebook with papermill, render offline HTML.

``run_notebook`` converts the jupytext notebook with the ``eits`` kernel, executes it
with papermill and the given parameters, and writes self-contained HTML (images
embedded, code hidden, no script, style or font from the network). A failing cell
raises :class:`ReportError` naming the notebook and the cell; no HTML is written then.
"""

from __future__ import annotations

import datetime as _dt
import os
import re
import subprocess
import tempfile
import time
from pathlib import Path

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


def provenance(parameters: dict, inputs: dict[str, str] | None = None) -> pd.DataFrame:
    """The provenance table every report shows: version, commit, parameters, inputs, time."""
    rows = [("eits version", __version__), ("git commit", git_commit()),
            ("run at", _dt.datetime.now().replace(microsecond=0).isoformat())]
    rows += [(f"parameter: {k}", str(v)) for k, v in parameters.items()]
    for name, sha in (inputs or {}).items():
        rows.append((f"input sha256: {name}", sha))
    return pd.DataFrame(rows, columns=["item", "value"]).set_index("item")


_SCRIPT = re.compile(r"<script\b[^>]*>.*?</script>", re.I | re.S)
_EXTERNAL = [
    re.compile(r"<link[^>]*\bhref\s*=\s*[\"']?(?:https?:)?//[^>]*>", re.I),
    re.compile(r"@import\s+url\([\"']?(?:https?:)?//[^)]*\)\s*;?", re.I),
    re.compile(r"@font-face\s*{[^}]*url\([\"']?(?:https?:)?//[^}]*}", re.I),
]


def make_offline(html: str) -> str:
    """A static page: no scripts at all, and no stylesheet, import or font from the network.

    The reports hold text, tables and embedded PNG figures, so nothing needs a script
    (nbconvert's template would otherwise load MathJax and mermaid from a CDN).
    """
    html = _SCRIPT.sub("", html)
    for rx in _EXTERNAL:
        html = rx.sub("", html)
    return html


def run_notebook(name: str, parameters: dict, out_html: str | os.PathLike, *,
                 keep_ipynb: str | os.PathLike | None = None) -> float:
    """Execute ``notebooks/<name>.py`` with ``parameters`` and write ``out_html``.

    Returns the run time in seconds. Raises :class:`ReportError` if a cell fails.
    """
    import jupytext
    import nbformat
    import papermill as pm
    from nbconvert import HTMLExporter

    src = NOTEBOOKS / f"{name}.py"
    if not src.exists():
        raise ReportError(f"no notebook {src}")
    out_html = Path(out_html)
    out_html.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        nb = jupytext.read(src)
        nb.metadata["kernelspec"] = {"name": KERNEL, "display_name": "Python (eits)",
                                     "language": "python"}
        in_nb = Path(tmp) / f"{name}.ipynb"
        out_nb = Path(tmp) / f"{name}.out.ipynb"
        nbformat.write(nb, in_nb)
        try:
            pm.execute_notebook(str(in_nb), str(out_nb), parameters=parameters,
                                kernel_name=KERNEL, cwd=str(REPO_ROOT), progress_bar=False,
                                log_output=False)
        except pm.PapermillExecutionError as exc:
            raise ReportError(
                f"notebook {src.name} failed in cell {exc.exec_count} ({exc.ename}: "
                f"{exc.evalue}); no report written"
            ) from None
        executed = nbformat.read(out_nb, as_version=4)
        exporter = HTMLExporter(template_name="lab", exclude_input=True, embed_images=True)
        exporter.exclude_input_prompt = True
        exporter.exclude_output_prompt = True
        body, _ = exporter.from_notebook_node(executed)
        tmp_html = out_html.with_suffix(".html.partial")
        tmp_html.write_text(make_offline(body), encoding="utf-8")
        os.replace(tmp_html, out_html)
        if keep_ipynb:
            Path(keep_ipynb).write_text(nbformat.writes(executed))
    return time.perf_counter() - t0


# =========================================================================== patient reports
PATIENT_NOTEBOOKS = ("02_stationary_periods", "03_drift_correction", "04_head_posture")
TITLES = {"02_stationary_periods": "Still periods", "03_drift_correction": "Drift correction",
          "04_head_posture": "Head posture"}

_CSS = """body{font-family:sans-serif;max-width:60em;margin:2em auto;color:#222}
table{border-collapse:collapse}td,th{padding:.25em .8em;border-bottom:1px solid #ddd;
text-align:left}th{background:#f3f3f3}.warn{background:#fff3cd;padding:.5em;margin:.3em 0}
.big{font-size:1.6em;font-weight:bold}"""


def _table(rows) -> str:
    import html

    return "<table>" + "".join(f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(str(v))}"
                               "</td></tr>" for k, v in rows) + "</table>"


def build_index(res, summary: dict, links: dict[str, str], run_s: float) -> str:
    """The report's index.html: headline figures, data quality, links, provenance."""
    import base64
    import html
    import io

    from eits import plots, posture

    ep = posture.Epochs.from_table(res.epochs, res.patient.surgery_end,
                                   eye=res.patient.operated_eye)
    buf = io.BytesIO()
    fig = plots.tilt_timeline(ep)
    fig.savefig(buf, format="png", dpi=80)
    import matplotlib.pyplot as plt

    plt.close(fig)
    img = base64.b64encode(buf.getvalue()).decode()
    s = summary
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
    quality = [
        ("recorded", f"{s['hours_recorded']:.1f} h at {qc.get('fs_hz', 0):.2f} Hz"),
        ("gaps", f"{len(res.gaps)} ({res.gaps['duration_s'].clip(lower=0).sum():.1f} s)"),
        ("skipped blocks", qc.get("n_blocks_skipped", 0)),
        ("clipped samples (acc / gyro)", f"{qc.get('clipped_acc')} / {qc.get('clipped_gyr')}"),
        ("probably off the head", f"{s['off_head_min']:.0f} min"),
        ("sensor calibration", "applied" if qc.get("calibrated") else "NONE"),
        ("drift model", qc.get("drift_model")),
    ]
    prov = [("patient (pseudonymised)", res.patient.id), ("eits version", __version__),
            ("git commit", git_commit()), ("parameters", res.params),
            ("run time", f"{run_s:.1f} s"),
            ("generated", _dt.datetime.now().replace(microsecond=0).isoformat())]
    prov += [(f"input sha256: {k}", v) for k, v in res.inputs.items()]
    warn = "".join(f'<div class="warn">warning: {html.escape(w)}</div>' for w in res.warnings)
    link_html = "<ul>" + "".join(f'<li><a href="{f}">{html.escape(t)}</a></li>'
                                 for t, f in links.items()) + "</ul>"
    return f"""<!DOCTYPE html><html><head><meta charset="utf-8">
<title>EITS report {html.escape(res.patient.id)}</title><style>{_CSS}</style></head><body>
<h1>EITS head-posture report: {html.escape(res.patient.id)}</h1>
<p class="big">{s['compliance_all_pct']:.1f} % of {s['hours_recorded']:.1f} h within
{s['headline_deg']:g} deg of supine</p>
{warn}<h2>Headline figures</h2>{_table(head)}
<h2>Tilt over 24 hours</h2><img alt="tilt timeline" src="data:image/png;base64,{img}" width="100%">
<h2>Data quality</h2>{_table(quality)}<h2>Reports</h2>{link_html}
<h2>Provenance</h2>{_table(prov)}</body></html>"""


def build_patient_report(patient_id: str, out_root: str | os.PathLike = REPO_ROOT / "reports",
                         *, jobs: int = 2) -> Path:
    """Run notebooks 02-04 for a patient and write ``<out_root>/<id>/`` with an index.html.

    The report is assembled in a temporary folder and moved into place only when every
    notebook succeeded; an earlier report of the patient is removed first, so a failure
    leaves no report that looks complete. Raises :class:`ReportError` naming the cell.
    """
    import shutil
    from concurrent.futures import ThreadPoolExecutor

    from eits import pipeline, posture

    t0 = time.perf_counter()
    out_root = Path(out_root)
    final = out_root / patient_id
    partial = out_root / f".{patient_id}.partial"
    shutil.rmtree(final, ignore_errors=True)
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    try:
        res = pipeline.process(patient_id)  # fills the cache the notebooks read
        t_proc = time.perf_counter() - t0
        bench = pipeline.bench_for(res.patient)
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            # the longest notebook first; the bench scores it shows are computed (and cached)
            # beside it, before the two short notebooks
            order = ["03_drift_correction", "bench", "02_stationary_periods", "04_head_posture"]
            futures = [pool.submit(pipeline.bench_scores, bench) if nb == "bench" else
                       pool.submit(run_notebook, nb, {"patient": patient_id},
                                   partial / f"{nb}.html")
                       for nb in order if nb != "bench" or bench]
            for f in futures:
                f.result()
        ep = posture.Epochs.from_table(res.epochs, res.patient.surgery_end,
                                       eye=res.patient.operated_eye)
        summary = posture.summary(ep, res.qc)
        links = {TITLES[nb]: f"{nb}.html" for nb in PATIENT_NOTEBOOKS}
        run_s = time.perf_counter() - t0
        (partial / "index.html").write_text(build_index(res, summary, links, run_s),
                                            encoding="utf-8")
        (partial / "summary.json").write_text(__import__("json").dumps(
            {"patient": patient_id, **summary, "processing_s": t_proc, "report_s": run_s},
            indent=1))
        os.replace(partial, final)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    return final
