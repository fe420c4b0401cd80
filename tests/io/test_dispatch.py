"""read_recording: the reader chosen by content, every qc key, one-line refusals."""

from __future__ import annotations

import shutil
import sys
import warnings

import numpy as np
import pytest
from conftest import real_file

from eits.io import (
    CwaFormatError,
    MissingExtraError,
    ReadParams,
    RecordingFormatError,
    RecordingWarning,
    content_hash,
    detect_format,
    read_cwa,
    read_geneactiv,
    read_gt3x,
    read_omgui_csv,
    read_recording,
)
from eits.io.recording import Recording

FILES = {
    "ax6_sample.cwa": ("cwa", read_cwa),
    "ax3_testfile.cwa": ("cwa", read_cwa),
    "actigraph_neo.gt3x": ("gt3x", read_gt3x),
    "actigraph_ism_enabled.gt3x": ("gt3x", read_gt3x),
    "gnactv_sample.bin": ("geneactiv", read_geneactiv),
    "ax3_testfile.csv": ("omgui_csv", read_omgui_csv),
    "ax6_testfile.csv": ("omgui_csv", read_omgui_csv),
}


def quiet(fn, *args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecordingWarning.__mro__[1])  # CwaWarning and ours
        return fn(*args, **kw)


@pytest.fixture(scope="module")
def cwa_qc_keys():
    return set(quiet(read_cwa, real_file("ax6_sample.cwa")).qc)


@pytest.mark.parametrize("name", FILES)
def test_content_picks_the_reader(name, cwa_qc_keys):
    fmt, reader = FILES[name]
    path = real_file(name)
    assert detect_format(path) == fmt
    rec = quiet(read_recording, path)
    direct = quiet(reader, path)
    assert isinstance(rec, Recording) and rec.source == str(path)
    np.testing.assert_array_equal(rec.acc_g, direct.acc_g)
    np.testing.assert_array_equal(rec.t_s, direct.t_s)
    # what the pipeline, cli info and the summary read from read_cwa's qc is there
    assert cwa_qc_keys <= set(rec.qc), sorted(cwa_qc_keys - set(rec.qc))
    for key in ("sample_start", "sample_count", "t_s", "temp_c", "segment"):
        assert key in rec.blocks
    assert rec.acc_g.dtype == np.float32 and rec.t_s.dtype == np.float64
    assert (rec.gyr_dps is None) == (rec.device.gyr_range_dps is None)
    assert 25 <= rec.device.fs_nominal_hz <= 400


def test_content_beats_the_name(tmp_path):
    """A .gt3x renamed .cwa is read as a .gt3x, with a warning; a .cwa renamed .bin too."""
    wrong = tmp_path / "recording.cwa"
    shutil.copy(real_file("actigraph_neo.gt3x"), wrong)
    with pytest.warns(RecordingWarning, match="named .cwa but its content is a ActiGraph"):
        rec = read_recording(wrong)
    assert rec.device.annotations["serial"] == "NEO1C04110003"
    odd = tmp_path / "odd.bin"
    shutil.copy(real_file("ax6_sample.cwa"), odd)
    with pytest.warns(RecordingWarning):
        assert read_recording(odd).device.device_id == 6011802
    plain = tmp_path / "noext"
    shutil.copy(real_file("gnactv_sample.bin"), plain)
    assert quiet(read_recording, plain).n_samples == 900  # no suffix: content alone


@pytest.mark.parametrize("content", [b"\x89PNG\r\n\x1a\n" + bytes(100), b"hello,world\n1,2\n",
                                     b"1,2,3\n4,5,6\n", bytes(range(256)) * 4])
def test_unknown_content_is_refused_in_one_line(tmp_path, content):
    path = tmp_path / "mystery.dat"
    path.write_bytes(content)
    with pytest.raises(RecordingFormatError) as e:
        read_recording(path)
    msg = str(e.value)
    assert msg.startswith(str(path)) and "\n" not in msg
    for fmt in ("Axivity .cwa", "ActiGraph .gt3x", "GENEActiv .bin", "OmGui"):
        assert fmt in msg


def test_the_suffix_hint_gives_that_readers_reason(tmp_path):
    """No content matches: the reader the suffix names says what is wrong."""
    bad = tmp_path / "broken.cwa"
    bad.write_bytes(b"XX" + bytes(2000))
    with pytest.raises(CwaFormatError, match="does not start with the 'MD' header"):
        read_recording(bad)
    cut = tmp_path / "cut.gt3x"
    cut.write_bytes(real_file("actigraph_ism_enabled.gt3x").read_bytes()[:3000])
    with pytest.raises(RecordingFormatError, match="zip") as e:
        read_recording(cut)
    assert "\n" not in str(e.value)
    csv = tmp_path / "few.csv"
    csv.write_text("1,2\n3,4\n")
    with pytest.raises(RecordingFormatError, match="expected 4 .* or 7"):
        read_recording(csv)


def test_empty_file_and_folder(tmp_path):
    empty = tmp_path / "empty.gt3x"
    empty.write_bytes(b"")
    with pytest.raises(RecordingFormatError, match="empty"):
        read_recording(empty)
    with pytest.raises(RecordingFormatError, match="folder"):
        read_recording(tmp_path)
    with pytest.raises(RecordingFormatError, match="cannot open"):
        read_recording(tmp_path / "missing.cwa")


def test_missing_extra_names_the_pip_line(tmp_path, monkeypatch):
    """A .gt3x of ACTIVITY3 records needs pygt3x; without it, one line says how to get it."""
    import zipfile

    monkeypatch.setitem(sys.modules, "pygt3x", None)
    monkeypatch.setitem(sys.modules, "pygt3x.reader", None)
    head = bytes([0x1E, 0x1B]) + (1616169420).to_bytes(4, "little") + (90).to_bytes(2, "little")
    x = 0
    for c in head:  # the payload is zeros: it leaves the XOR as it is
        x ^= c
    path = tmp_path / "cpiw.gt3x"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("info.txt", "Serial Number: CPW1C48210013\nSample Rate: 32\n")
        z.writestr("log.bin", head + bytes(90) + bytes([~x & 0xFF]))
    with pytest.raises(MissingExtraError) as e:
        read_recording(path)
    msg = str(e.value)
    assert "pip install 'eits[gt3x]'" in msg and "\n" not in msg and msg.startswith(str(path))
    assert isinstance(e.value, CwaFormatError)  # the cli's one-line handler covers it


def test_params_content_hash_for_every_format():
    p = ReadParams(content_hash="sha256")
    for name in ("actigraph_ism_enabled.gt3x", "gnactv_sample.bin", "ax3_testfile.csv",
                 "ax6_sample.cwa"):
        rec = quiet(read_recording, real_file(name), params=p)
        assert rec.qc["content_hash"] == content_hash(real_file(name), "sha256")
    assert quiet(read_recording, real_file("gnactv_sample.bin")).qc["content_hash"] is None


def test_errors_survive_a_process_boundary():
    import pickle

    e = MissingExtraError("f.gt3x", None, "needs pygt3x; pip install 'eits[gt3x]'")
    back = pickle.loads(pickle.dumps(e))
    assert type(back) is MissingExtraError and str(back) == str(e)


def test_numbers_beyond_reason_in_a_file_are_one_line(tmp_path, real):
    """Fifth hostile pass: 'Number of Pages:inf' in a GENEActiv header raised
    OverflowError; CSV rows 1e308 s apart ZeroDivisionError; a NaN gain read NaN data."""
    from eits.io import RecordingFormatError, read_recording

    src = real("gnactv_sample.bin").read_bytes()
    for old, new in ((b"Number of Pages:", b"Number of Pages:inf\r\nX:"),
                     (b"x gain:", b"x gain:nan\r\nX:")):
        f = tmp_path / "g.bin"
        f.write_bytes(src.replace(old, new, 1))
        with pytest.raises(RecordingFormatError):
            read_recording(f)
    c = tmp_path / "c.csv"
    c.write_text("-1e308,0,0,1\n1e308,0,0,1\n")
    with pytest.raises(RecordingFormatError, match="apart"):
        read_recording(c)
