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
