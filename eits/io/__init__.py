"""Raw-file input and output: the only code that reads raw recordings."""

from eits.io.cwa import CwaFormatError, CwaWarning, ReadParams, content_hash, read_cwa
from eits.io.cwa_write import write_cwa
from eits.io.dispatch import (
    MissingExtraError,
    RecordingFormatError,
    RecordingWarning,
    detect_format,
    read_recording,
)
from eits.io.geneactiv import read_geneactiv
from eits.io.gt3x import read_gt3x
from eits.io.omgui import read_omgui_csv
from eits.io.recording import DeviceInfo, Recording

__all__ = [
    "CwaFormatError", "CwaWarning", "DeviceInfo", "MissingExtraError", "ReadParams",
    "Recording", "RecordingFormatError", "RecordingWarning", "content_hash", "detect_format",
    "read_cwa", "read_geneactiv", "read_gt3x", "read_omgui_csv", "read_recording", "write_cwa",
]
