"""Notebook reports: run a py:percent notebook with papermill, render offline HTML.

``run_notebook`` converts the jupytext notebook with the ``eits`` kernel, executes it
with papermill and the given parameters, and writes self-contained HTML (images
embedded, code hidden, no script, style or font from the network). A failing cell
raises :class:`ReportError` naming the notebook and the cell; no HTML is written then.
"""

from __future__ import annotations

import ast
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
    """Where the still periods of a result come from and where the review copy is."""
    info = res.qc.get("periods", {})
    if info.get("reviewed_file"):
        return (f"These are the reviewed periods of `{info['reviewed_file']}` (registry "
                f"`periods_file`), used as given: {info['used']} periods.")
    return (f"{info.get('detected', '?')} periods detected; {info.get('too_short', 0)} shorter "
            f"than the minimum and {info.get('rejected', 0)} inconsistent with their "
            f"neighbours (slow turns) were left out: {info.get('used', len(res.periods))} "
            f"used. They are written to `data/interim/{res.patient.id}/periods_for_review.csv`;"
            " copy the file outside `data/interim`, edit it, and set the registry's "
            "`periods_file` to use the reviewed periods instead.")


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
                 keep_ipynb: str | os.PathLike | None = None) -> float:
    """Execute ``notebooks/<name>.py`` with ``parameters`` and write ``out_html`` atomically.

    A parameter the notebook does not declare is an error (nothing runs). Returns the run
    time in seconds. Raises :class:`ReportError` if a cell fails; nothing is written then.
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
            pm.execute_notebook(str(in_nb), str(out_nb), parameters=parameters,
                                kernel_name=KERNEL, cwd=str(REPO_ROOT), progress_bar=False,
                                log_output=False)
        except pm.PapermillExecutionError as exc:
            raise ReportError(
                f"notebook {src.name} failed in cell {exc.exec_count} ({exc.ename}: "
                f"{exc.evalue}); no report written"
            ) from None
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
        fsutil.write_text(out_html, without_paths(make_offline(body)))
        if keep_ipynb:
            fsutil.write_text(keep_ipynb, nbformat.writes(executed))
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

    from eits import plots

    ep = res.posture()
    buf = io.BytesIO()
    fig = plots.tilt_timeline(ep)
    fig.savefig(buf, format="png", dpi=80)
    import matplotlib.pyplot as plt

    plt.close(fig)
    img = base64.b64encode(buf.getvalue()).decode()
    s = Shown(summary)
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
            ("git commit", git_commit()), ("processed result (cache key)", res.key),
            ("run time", f"{run_s:.1f} s"),
            ("generated", _dt.datetime.now().replace(microsecond=0).isoformat())]
    prov += [(f"input sha256: {k}", v) for k, v in res.inputs.items()]
    warn = "".join(f'<div class="warn">warning: {html.escape(w)}</div>'
                   for w in [*res.warnings, *ep.warnings])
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
<h2>Provenance</h2>{_table(prov)}
<h3>Parameters</h3>{_table(res.run_params.rows())}</body></html>"""


#: Files a report run writes into ``reports/<id>/`` (the only ones it ever deletes there).
MARKER = ".eits-report"
REPORT_FILES = ("index.html", "[0-9][0-9]_*.html", "summary.json", MARKER)


def _json_safe(x):
    """NaN and infinities -> None, numpy scalars -> Python, recursively (valid JSON)."""
    import math

    import numpy as np

    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_safe(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, pd.Timestamp):
        return x.isoformat()
    return x


def publish(partial: Path, final: Path, out_root: Path) -> None:
    """Put the complete report folder ``partial`` in place of ``final``.

    The old report is renamed aside, the new one renamed in, then the old one's files
    (only those a report run writes, :data:`REPORT_FILES`) are deleted; anything else a
    person put in the old folder is moved into the new one. An interruption between the
    two renames leaves the old report in ``.<id>.old-*``, which the next run restores.
    """
    from eits import fsutil

    fsutil.ensure_inside(partial, out_root, "report")
    fsutil.ensure_inside(final, out_root, "report")
    old = None
    if final.exists():
        if not final.is_dir() or final.is_symlink():
            raise fsutil.SafetyError(f"{final} is not a report folder; move it away")
        old = Path(tempfile.mkdtemp(prefix=f".{final.name}.old-", dir=out_root))
        old.rmdir()
        os.replace(final, old)
    os.replace(partial, final)
    if old is not None:
        fsutil.remove_owned(old, out_root, REPORT_FILES)
        for f in old.iterdir():  # not ours: keep it, in the new report folder
            target = final / f.name
            if not target.exists():
                os.replace(f, target)
        import contextlib

        with contextlib.suppress(OSError):
            old.rmdir()


def _recover(out_root: Path, patient_id: str) -> None:
    """Clean up after an interrupted run: restore an old report renamed aside, and delete
    the files of unfinished temporary folders (only files a report run writes)."""
    from eits import fsutil

    final = out_root / patient_id
    olds = sorted(out_root.glob(f".{patient_id}.old-*"))
    if not final.exists() and olds:
        os.replace(olds.pop(), final)
    for d in [*olds, *out_root.glob(f".{patient_id}.partial-*")]:
        if d.is_dir() and not d.is_symlink():
            fsutil.remove_owned(d, out_root, REPORT_FILES, rmdir=True)


def build_patient_report(patient_id: str, out_root: str | os.PathLike | None = None,
                         *, jobs: int = 2, registry=None) -> Path:
    """Process a patient once and write ``<out_root>/<id>/``: notebooks 02-04 and an index.

    The id is checked (:func:`eits.config.check_id`) and looked up in the registry before
    anything is written. One run per patient at a time (a lock). The pipeline and the model
    comparison run once, here; every page reads that one cached result by its key. The
    report is assembled in a temporary folder of its own and published only when every
    page succeeded (:func:`publish`): a failure or Ctrl-C leaves the previous report as it
    was. Raises :class:`ReportError` naming the failing cell.
    """
    import json
    from concurrent.futures import ThreadPoolExecutor

    from eits import compare, fsutil, pipeline
    from eits.config import check_id, load_registry

    t0 = time.perf_counter()
    check_id(patient_id, "patient")
    reg = registry or load_registry()
    entry = reg.patient(patient_id)  # an unknown id stops here, before anything is touched
    out_root = Path(out_root) if out_root else reg.root / "reports"
    fsutil.refuse_raw(out_root, reg.root / "data" / "raw", "report folder")
    out_root.mkdir(parents=True, exist_ok=True)
    final = out_root / patient_id
    fsutil.ensure_inside(final, out_root, "report")
    times: dict[str, float] = {}
    with fsutil.exclusive(out_root / f".{patient_id}.lock", f"a report of patient {patient_id}"):
        _recover(out_root, patient_id)
        partial = Path(tempfile.mkdtemp(prefix=f".{patient_id}.partial-", dir=out_root))
        try:
            truth = None
            if entry.truth:
                from eits.simulate import Truth

                truth = Truth.load(entry.truth)
            res = pipeline.process(patient_id, registry=reg)
            need = not res.from_cache or not compare.is_cached(res, truth=truth)
            if need:  # the full-rate arrays for the comparison; saved to the same key
                res = pipeline.process(patient_id, registry=reg, keep_arrays=True)
            times["processing"] = time.perf_counter() - t0
            params = {"patient": patient_id, "key": res.key}
            with ThreadPoolExecutor(max_workers=jobs) as pool:
                def nb(name):
                    return pool.submit(run_notebook, name, params, partial / f"{name}.html")

                # pages 02 and 04 read only the processed result: they run while the
                # comparison and the bench scores are computed for page 03
                f02 = nb("02_stationary_periods")
                t1 = time.perf_counter()
                compare.comparison(res, truth=truth, registry=reg)
                for b in compare.benches_for(entry, reg):
                    compare.bench_scores(b, registry=reg, params=res.run_params)
                times["comparison and bench scores"] = time.perf_counter() - t1
                res.recording = res.q_head = res.gyr_uncorrected = None  # free 24 h arrays
                f04 = nb("04_head_posture")
                f03 = nb("03_drift_correction")
                for name, f in (("02_stationary_periods", f02), ("04_head_posture", f04),
                                ("03_drift_correction", f03)):
                    times[f"notebook {name}"] = f.result()
            summary = res.summary()
            links = {TITLES[nb]: f"{nb}.html" for nb in PATIENT_NOTEBOOKS}
            run_s = time.perf_counter() - t0
            fsutil.write_text(partial / "index.html", build_index(res, summary, links, run_s))
            fsutil.write_text(partial / "summary.json", json.dumps(_json_safe(
                {"patient": patient_id, "key": res.key, **summary,
                 "processing_s": times["processing"], "report_s": run_s}),
                indent=1, allow_nan=False))
            fsutil.write_text(partial / MARKER, f"eits report of {patient_id}, key {res.key}\n")
            publish(partial, final, out_root)
        except BaseException:
            fsutil.remove_owned(partial, out_root, REPORT_FILES, rmdir=True)
            raise
    times["total"] = time.perf_counter() - t0
    build_patient_report.last_timings = times
    return final
