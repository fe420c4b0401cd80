"""Running a notebook: a py:percent notebook executed with papermill and its
parameters, rendered to self-contained HTML (images embedded, code hidden, no script,
style or font from the network; :func:`make_offline`), titled with the page and whom it
is about (:func:`notebook_title`), its tables and figures shown by
:mod:`eits.reporting.display`. A failing cell raises :class:`ReportError` naming the
notebook and the cell; no HTML is written then."""

from __future__ import annotations

import ast
import datetime as _dt
import os
import subprocess
import time
from pathlib import Path

import pandas as pd

from eits import __version__
from eits._strict import typed

REPO_ROOT = Path(__file__).resolve().parents[2]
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
    faulty = (f"; {esc(info['faulty'])} touching a sensor fault were left out"
              if info.get("faulty") else "")
    detected, used = info.get("detected"), info.get("used", len(res.periods))
    short, rejected = info.get("too_short", 0), info.get("rejected", 0)
    counts = (f"{esc(detected if detected is not None else '?')} periods detected; "
              f"{esc(short)} shorter than the minimum and {esc(rejected)} inconsistent with "
              "their neighbours (slow turns) were left out")
    if detected is not None:  # the count after trimming: a period trimmed in its middle
        # is two periods, one trimmed below the minimum none
        kept = detected - short - rejected
        net = used + info.get("faulty", 0) - kept
        counts += (f", leaving {esc(kept)}; trimming each where its rate departs from its "
                   f"own bias {'added' if net >= 0 else 'removed'} {esc(abs(net))} "
                   "(a period cut in its middle counts "
                   "twice, one trimmed below the minimum not at all)")
    return (f"<p>{counts}{faulty}: {esc(used)} used. They are written to "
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
    """The parameters a notebook declares (its cell tagged ``parameters``), name -> default.
    The notebook is inspected as an object: papermill's reads of a path chdir the process
    (see :func:`run_notebook`)."""
    import copy

    import papermill as pm

    out = {}
    for k, v in pm.inspect_notebook(copy.deepcopy(nb)).items():
        try:
            out[k] = ast.literal_eval(v["default"])
        except (ValueError, SyntaxError):
            out[k] = v["default"]
    return out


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


#: What every page's title ends with (:func:`page_title`).
SITE = "EITS head-posture report"


def page_title(page: str, subject: str | None = None) -> str:
    """A page's ``<title>``: the page, then whom it is about (``"patient p01"``, ``"sensor
    5963777"``), then the site: a browser tab or a bookmark tells the pages apart."""
    return " - ".join(x for x in (page, subject, SITE) if x)


def notebook_title(nb, parameters: dict) -> str:
    """The title of a notebook's page (:func:`page_title`): the notebook's own heading
    (its first ``# `` line) and the patient or the sensor its parameters name."""
    heading = next((line[2:].strip() for c in nb.cells if c.cell_type == "markdown"
                    for line in c.source.splitlines() if line.startswith("# ")), "")
    subject = None
    if parameters.get("patient"):
        subject = f"patient {parameters['patient']}"
    elif parameters.get("sensor"):
        sensor = str(parameters["sensor"])
        subject = f"sensor {Path(sensor).stem if sensor.endswith('.cwa') else sensor}"
    return page_title(heading, subject)


def run_notebook(name: str, parameters: dict, out_html: str | os.PathLike, *,
                 keep_ipynb: str | os.PathLike | None = None,
                 timings: dict | None = None, owned: str | None = None) -> float:
    """Execute ``notebooks/<name>.py`` with ``parameters`` and write ``out_html`` atomically.

    A parameter the notebook does not declare is an error (nothing runs). Returns the run
    time in seconds; ``timings`` (a dict), if given, receives its parts: ``execute_s``
    (kernel start and cells) and ``html_s`` (the HTML export). ``owned``: the manifest
    group the page is recorded in (:func:`eits.fsutil.atomic_path`; a report's pages).
    The kernel starts with :mod:`eits.reporting.display` installed (one header row per
    table, each figure's alternative text); the page's title is :func:`notebook_title`.
    Raises :class:`ReportError` if a cell fails; nothing is written then.
    """
    import jupytext
    import nbformat
    import papermill as pm
    from nbconvert import HTMLExporter

    from eits import fsutil
    from eits.reporting.display import STARTUP

    src = notebook_path(name)
    nb = jupytext.read(src)
    declared = notebook_parameters(nb)
    unknown = sorted(set(parameters) - set(declared))
    if unknown:
        raise ReportError(f"notebook {name} has no parameter(s) {', '.join(unknown)}; its "
                          f"parameters: {', '.join(declared) or 'none'}")
    try:  # the one coercer of every setting (eits._strict.typed)
        parameters = {k: typed(f"parameter {k}", v, declared[k])
                      for k, v in parameters.items()}
    except ValueError as exc:
        raise ReportError(str(exc)) from None
    out_html = Path(out_html)
    t0 = time.perf_counter()
    nb.metadata["kernelspec"] = {"name": KERNEL, "display_name": "Python (eits)",
                                 "language": "python"}
    try:
        # no cwd and no file: papermill's reads and writes of a path chdir the whole
        # process to a folder it keeps globally, and three pages run at once in threads
        # (one thread's restore could leave another's folder: the process's working
        # folder moved). The notebook goes in and comes back as an object; the kernel
        # starts in this process's folder; every path it gets is absolute.
        executed = pm.execute_notebook(nb, None, parameters=parameters,
                                       kernel_name=KERNEL, progress_bar=False,
                                       log_output=False,
                                       # the kernel's own log (its loopback-TCP notice,
                                       # the interrupt of a slow shutdown) is not for the
                                       # reader; a failing cell or a dead kernel is
                                       # raised here all the same
                                       extra_arguments=["--IPKernelApp.log_level=CRITICAL",
                                                        # the page, in the kernel's
                                                        # command line (ps, the memory
                                                        # benchmark); an unknown
                                                        # class's setting, ignored
                                                        f"--EitsPage.name={name}",
                                                        # tables and figures as every
                                                        # page shows them
                                                        "--IPKernelApp.exec_lines="
                                                        + STARTUP])
    except pm.PapermillExecutionError as exc:
        raise ReportError(
            f"notebook {src.name} failed in cell {exc.exec_count} ({exc.ename}: "
            f"{exc.evalue}); no report written"
        ) from None
    t_export = time.perf_counter()
    executed.metadata.get("papermill", {}).pop("input_path", None)  # (the notebook)
    for cell in executed.cells:  # library noise on stderr is not for the reader; the
        # warnings that matter are shown by the notebooks themselves
        if cell.get("outputs"):
            cell.outputs = [o for o in cell.outputs
                            if not (o.get("output_type") == "stream"
                                    and o.get("name") == "stderr")]
    executed.metadata["title"] = notebook_title(executed, {**declared, **parameters})
    exporter = HTMLExporter(template_name="lab", exclude_input=True, embed_images=True,
                            extra_template_paths=[str(Path(__file__).parent / "templates")],
                            template_file="page.html.j2")  # figures' alt text
    exporter.exclude_input_prompt = True
    exporter.exclude_output_prompt = True
    body, _ = exporter.from_notebook_node(executed)
    if _PRINT_CSS not in body:  # every page prints (A4 and Letter); nbconvert's own
        # "@media print" rules do not keep headings with what follows
        body = body.replace("</head>", f"<style>{print_css()}</style></head>", 1)
    fsutil.write_text(out_html, make_offline(without_paths(body)), owned=owned)
    if keep_ipynb:
        fsutil.write_text(keep_ipynb, nbformat.writes(executed))
    t1 = time.perf_counter()
    if timings is not None:
        timings.update(execute_s=t_export - t0, html_s=t1 - t_export)
    return t1 - t0


_PRINT_CSS = """@media print{@page{size:A4;margin:12mm}
body{max-width:none!important;margin:0!important;font-size:10pt}
h1,h2,h3,h4{break-after:avoid;page-break-after:avoid;break-inside:avoid}
.jp-MarkdownCell{break-after:avoid;page-break-after:avoid;break-inside:avoid}
.jp-MarkdownCell+.jp-CodeCell,.jp-MarkdownCell+.jp-MarkdownCell{break-before:avoid;
page-break-before:avoid}
img,svg,tr,.jp-OutputArea-child,.keep{break-inside:avoid;page-break-inside:avoid}
.jp-OutputArea-child:first-child:not(:last-child){break-after:avoid;page-break-after:avoid}
img{max-width:100%!important;height:auto!important}
table{font-size:7.5pt;max-width:100%!important;width:auto!important}
td,th{padding:.1em .35em!important;white-space:normal!important}
*{overflow:visible!important;max-height:none!important}
.jp-OutputArea-output,.jp-RenderedHTMLCommon,.jp-Cell,.jp-Notebook{overflow:visible!important;
padding:0!important}
a{color:inherit;text-decoration:none}.noprint{display:none}
.warn,.sim{border:1px solid #888}}"""


def print_css() -> str:
    """The print style of every page (A4 and Letter): headings kept with what follows, no
    figure or table row split, wide tables shrunk to the page, no scrollbars printed. For
    the notebook pages: ``"<style>" + print_css() + "</style>"`` in the page's HTML."""
    return _PRINT_CSS
