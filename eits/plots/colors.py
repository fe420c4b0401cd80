"""The colours of every figure: one per drift model or estimator (:data:`MODEL_COLORS`) and
one per sensor axis (:data:`AXIS_COLORS`), the same on every page, so that a reader who
learnt "blue is temperature_interp" on one figure reads the next one the same way.

The palette is Okabe & Ito's (2008, "Color universal design", jfly.iam.u-tokyo.ac.jp/color),
distinguishable with every common colour-vision deficiency; its yellow is left out (too
light for a line on white) and grey is added for the raw recording.
"""

from __future__ import annotations

import re

#: Okabe-Ito colours by name (hex).
OKABE_ITO = {"black": "#000000", "orange": "#E69F00", "sky blue": "#56B4E9",
             "bluish green": "#009E73", "blue": "#0072B2", "vermillion": "#D55E00",
             "reddish purple": "#CC79A7"}

#: Colour of each version of a recording a figure compares, by model id (the drift models
#: of :data:`eits.drift.MODELS`, "raw" for the uncalibrated recording, and the second
#: estimator of the comparison: Madgwick, the offline estimator, VQF, Fusion). Labels as
#: the comparisons write them ("calibrated only", "linear regression", "temperature_interp
#: (this report's model)", "Madgwick (beta 0.1), temperature_interp") are mapped to these
#: ids by :func:`model_id`.
MODEL_COLORS = {
    "raw": "#999999",
    "none": OKABE_ITO["black"],
    "linear_regression": OKABE_ITO["vermillion"],
    "linear_interp": OKABE_ITO["orange"],
    "nmni": OKABE_ITO["reddish purple"],
    "temperature": OKABE_ITO["sky blue"],
    "temperature_interp": OKABE_ITO["blue"],
    "madgwick": OKABE_ITO["bluish green"],
    "offline": OKABE_ITO["bluish green"],
    "vqf": "#7F6000",
    "fusion": "#5C3A92",
}

#: Colour of each sensor axis (gyroscope and accelerometer traces, per-axis panels).
AXIS_COLORS = {"x": OKABE_ITO["blue"], "y": OKABE_ITO["orange"], "z": OKABE_ITO["bluish green"]}

_ALIASES = {"calibrated": "none", "calibrated only": "none", "linear regression":
            "linear_regression", "offline estimator": "offline"}


def model_id(label: str) -> str:
    """The model id (a key of :data:`MODEL_COLORS`) of a label a comparison writes: the
    name itself, "calibrated"/"calibrated only" for "none", "<model> (this report's
    model)" for the model, "Madgwick (beta 0.1), <model>" / "offline estimator, <model>"
    / "VQF (...)" for that estimator. Raises KeyError for a label of no known model."""
    text = str(label).strip()
    head = re.split(r"[,(]", text, maxsplit=1)[0].strip()
    for cand in (text, head, head.lower()):
        cand = _ALIASES.get(cand, cand)
        if cand in MODEL_COLORS:
            return cand
    raise KeyError(f"no colour for the model {label!r}: add it to eits.plots.colors."
                   "MODEL_COLORS")


def model_color(label: str) -> str:
    """The colour of a model's label (:func:`model_id`, :data:`MODEL_COLORS`)."""
    return MODEL_COLORS[model_id(label)]

#: Colour of each hour status of the regimen (:data:`eits.regimen.HOUR_STATUSES`; Okabe &
#: Ito's green, vermillion and yellow, and a light grey for the time nothing was recorded),
#: with the mark drawn in the cell, so that a print in grey still tells them apart.
REGIMEN_COLORS = {"met": OKABE_ITO["bluish green"], "not met": OKABE_ITO["vermillion"],
                  "undetermined": "#F0E442", "not recorded": "#D9D9D9"}
REGIMEN_MARKS = {"met": "", "not met": "\u00d7", "undetermined": "?", "not recorded": ""}
