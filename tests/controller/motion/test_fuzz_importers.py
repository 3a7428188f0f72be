"""Every importer, and the design JSON and CSV readers, under a fuzzer.

Real files (the DeepMimic clips the ``pybullet`` wheel ships; BVH and ASF/AMC from
``../shared/motions``; an AMASS-layout ``.npz`` and one of our clip files made from a real
clip) are mutated in memory -- bytes flipped, inserted and deleted, lines dropped, repeated,
swapped and cut, numbers replaced by NaN, infinities, huge, tiny and malformed ones, arrays
reshaped and retyped -- and written to ``tmp_path``. The only outcomes allowed are a parsed,
finite clip (or design) or the project's own error naming the file; never a hang (a time limit
per example), a crash or a stray exception type. Seeded (``derandomize``) and bounded, so CI
runs the same examples every time in a few seconds per reader.
"""
from __future__ import annotations

import contextlib
import io
import json
import re
import signal
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from bodies import Design, DesignError, read_designs_csv, write_designs_csv
from controller.motion.clip import CONTROL_FPS, Clip
from controller.motion.importing import ImportOptions, import_clip
from controller.motion.source import MotionFormatError, NotMotionFile
from shared_data import SHARED_MOTIONS, requires_shared

pytestmark = pytest.mark.filterwarnings(        # overflowing numbers are the point here
    "ignore::RuntimeWarning", "ignore::numpy.exceptions.ComplexWarning")

LIMIT_S = 30.0
"""One import taking longer than this counts as a hang (a warm one takes ~0.1 s)."""


def _fuzz(n: int):
    return settings(max_examples=n, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow, HealthCheck.data_too_large])


class Hang(BaseException):
    """Raised by the alarm: a BaseException, so the code under test cannot swallow it."""


@contextlib.contextmanager
def time_limit(seconds: float = LIMIT_S):
    def alarm(signum, frame):
        raise Hang(f"still running after {seconds} s")
    old = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


# ---- mutations ------------------------------------------------------------------------------
SPECIAL_NUMBERS = [b"nan", b"NaN", b"inf", b"-inf", b"Infinity", b"-Infinity", b"1e308",
                   b"-1e308", b"1e400", b"0", b"-0", b"0.0", b"1e-320", b"1e-300", b"1e300",
                   b"9" * 400, b"9" * 5000, b"", b"1.2.3", b"-", b"1e", b"0x1F", b"1e6", b"-1e6",
                   b"12345678901234567890", b"3", b"-1"]
NUMBER = re.compile(rb"-?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?")
OPS = ("number", "number", "number", "byte", "insert", "delete", "drop_line", "dup_line",
       "swap_lines", "truncate", "junk_line")


def _number(data: st.DataObject) -> bytes:
    if data.draw(st.booleans(), label="special number"):
        return data.draw(st.sampled_from(SPECIAL_NUMBERS))
    return repr(data.draw(st.floats(allow_nan=True, allow_infinity=True))).encode()


def mutate(data: st.DataObject, raw: bytes, *, max_ops: int = 4) -> bytes:
    """``raw`` with one to ``max_ops`` random edits of bytes, lines or numbers."""
    for op in data.draw(st.lists(st.sampled_from(OPS), min_size=1, max_size=max_ops), label="ops"):
        if op == "number":
            spans = [m.span() for m in NUMBER.finditer(raw)]
            if spans:
                a, b = spans[data.draw(st.integers(0, len(spans) - 1))]
                raw = raw[:a] + _number(data) + raw[b:]
            continue
        if op in ("byte", "insert", "delete", "truncate"):
            i = data.draw(st.integers(0, max(len(raw) - 1, 0)))
            if op == "byte" and raw:
                raw = raw[:i] + bytes([data.draw(st.integers(0, 255))]) + raw[i + 1:]
            elif op == "insert":
                raw = raw[:i] + data.draw(st.binary(min_size=1, max_size=16)) + raw[i:]
            elif op == "delete":
                raw = raw[:i] + raw[i + data.draw(st.integers(1, 64)):]
            else:
                raw = raw[:i]
            continue
        lines = raw.split(b"\n")
        i = data.draw(st.integers(0, len(lines) - 1))
        if op == "drop_line":
            del lines[i]
        elif op == "dup_line":
            lines.insert(i, lines[i])
        elif op == "swap_lines":
            j = data.draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        else:
            lines[i] = data.draw(st.sampled_from(
                [b"", b"}", b"{", b"]", b"[", b"\x00", b"\xff\xfe", b"MOTION", b"Frames: 3",
                 b":DEGREES", b"end", b"1", b"root 0 0 0", b"a" * 200_000]))
        raw = b"\n".join(lines)
    return raw


# ---- what may come out ----------------------------------------------------------------------
def check_clip_or_error(path: Path, options: ImportOptions = ImportOptions(), *,
                        fps: float | None = CONTROL_FPS) -> Clip | None:
    """Import ``path`` under the time limit: a finite, well-formed clip, or the project's own
    error naming the file (returned as None)."""
    try:
        with time_limit():
            clip = import_clip(path, options=options)
    except (MotionFormatError, NotMotionFile) as err:
        assert str(path) in str(err), f"the error does not name the file: {err}"
        return None
    assert isinstance(clip, Clip) and clip.n_frames >= 1
    assert np.isfinite(clip.root_pos).all() and np.isfinite(clip.rot).all()
    assert np.allclose(np.linalg.norm(clip.rot, axis=-1), 1.0, atol=1e-6)
    assert np.isfinite(clip.fps) and clip.fps > 0 and (fps is None or clip.fps == fps)
    return clip


@pytest.fixture(scope="module", autouse=True)
def _warm():
    """The base body (built once per process, ~3 s) before the first timed example."""
    from controller.motion.retarget import default_body
    default_body()


# ---- DeepMimic --------------------------------------------------------------------------------
def _deepmimic_sources() -> list[Path]:
    from controller.motion.library import builtin_motion_files
    files = [p for p in builtin_motion_files() if p.name in ("humanoid3d_walk.txt", "humanoid3d_run.txt")]
    sideflip = SHARED_MOTIONS / "deepmimic" / "data" / "motions" / "humanoid3d_sideflip.txt"
    return files + ([sideflip] if sideflip.is_file() else [])   # non-unit quaternions


_JSON_VALUES = [None, True, "1.0", "abc", [], [1.0], {}, 0, -1, 1e308, 10 ** 400, float("nan"),
                float("inf"), 1e-300, 1e6]


def _mutate_deepmimic(data: st.DataObject, raw: bytes) -> bytes:
    """A structural edit of the parsed JSON, or a byte-level one of the text."""
    if not data.draw(st.booleans(), label="structural"):
        return mutate(data, raw)
    doc = json.loads(raw)
    frames = doc["Frames"]
    op = data.draw(st.sampled_from(["one_frame", "no_frames", "short_row", "long_row", "value",
                                    "durations", "frames_value", "loop_key"]))
    k = data.draw(st.integers(0, len(frames) - 1))
    if op == "one_frame":
        doc["Frames"] = [frames[k]]
    elif op == "no_frames":
        doc["Frames"] = []
    elif op == "short_row":
        frames[k] = frames[k][:data.draw(st.integers(0, 43))]
    elif op == "long_row":
        frames[k] = frames[k] + [0.0]
    elif op == "value":
        frames[k][data.draw(st.integers(0, 43))] = data.draw(st.sampled_from(_JSON_VALUES))
    elif op == "durations":
        value = data.draw(st.sampled_from([0.0, -0.1, 1e-300, 1e-9, 1e6, 1e300]))
        for row in frames:
            row[0] = value
    elif op == "frames_value":
        doc["Frames"] = data.draw(st.sampled_from(_JSON_VALUES))
    else:
        doc[data.draw(st.sampled_from(["Loop", "Frames2", "Skeleton"]))] = "wrap"
    return json.dumps(doc).encode()


@_fuzz(60)
@given(data=st.data())
def test_deepmimic_importer_under_fuzzing(tmp_path, data):
    source = data.draw(st.sampled_from(_deepmimic_sources()), label="source")
    path = tmp_path / source.name
    path.write_bytes(_mutate_deepmimic(data, source.read_bytes()))
    check_clip_or_error(path)


def test_deepmimic_known_bad_values_fail_cleanly(tmp_path):
    """Values the fuzzer found (each once a stray exception) and a one-frame clip."""
    from controller.motion.library import builtin_motion_files
    src = next(p for p in builtin_motion_files() if p.name == "humanoid3d_walk.txt")
    doc = json.loads(src.read_text())
    path = tmp_path / "humanoid3d_walk.txt"
    cases = {"a 401-digit integer": "1" + "0" * 400, "a 5000-digit integer": "9" * 5000}
    for what, token in cases.items():
        text = json.dumps(doc).replace(json.dumps(doc["Frames"][3][5]), token, 1)
        path.write_text(text)
        with pytest.raises(MotionFormatError, match="humanoid3d_walk.txt"):
            import_clip(path)
    path.write_text('{"Frames": ' + "[" * 50_000 + "]" * 50_000 + "}")     # nested too deep
    with pytest.raises(MotionFormatError, match="humanoid3d_walk.txt: not valid JSON"):
        import_clip(path)
    path.write_text(json.dumps({**doc, "Frames": [[1e300] * 44] * 3}))   # lengths overflow
    with pytest.raises(MotionFormatError, match="rotation"):
        import_clip(path)
    slow = [[1e6] + row[1:] for row in doc["Frames"]]                   # 1e6 s a frame
    path.write_text(json.dumps({**doc, "Frames": slow}))
    with pytest.raises(MotionFormatError, match="more than 3600 s: is the frame rate right"):
        import_clip(path)
    path.write_text(json.dumps({**doc, "Frames": doc["Frames"][5:6]}))   # one frame: a pose
    clip = check_clip_or_error(path)
    assert clip is not None and clip.n_frames == 1


# ---- BVH --------------------------------------------------------------------------------------
def _crop_bvh(raw: bytes, keep: int) -> bytes:
    """The header and the first ``keep`` frame rows, with ``Frames:`` saying so."""
    head, _, motion = raw.partition(b"MOTION")
    lines = motion.replace(b"\r\n", b"\n").split(b"\n")
    frames_at = next(i for i, line in enumerate(lines) if line.startswith(b"Frames:"))
    rows = lines[frames_at + 2:frames_at + 2 + keep]
    return b"\n".join([head + b"MOTION", f"Frames: {keep}".encode(), lines[frames_at + 1], *rows, b""])


def _bvh_sources() -> list[tuple[str, bytes]]:
    cmu = SHARED_MOTIONS / "cmu_bvh" / "samples" / "02_01.bvh"
    salsa = SHARED_MOTIONS / "cmu_bvh" / "salsa" / "60_01_scaled.bvh"
    return [(p.name, _crop_bvh(p.read_bytes(), 24)) for p in (cmu, salsa)]


@requires_shared
def test_cropped_real_sources_import(tmp_path):
    """What the BVH and ASF/AMC fuzzers start from imports cleanly."""
    for name, raw in _bvh_sources():
        (tmp_path / name).write_bytes(raw)
        clip = check_clip_or_error(tmp_path / name)
        assert clip is not None and clip.n_frames >= 5
    for amc_name, amc, asf_name, asf in _amc_sources():
        (tmp_path / asf_name).write_bytes(asf)
        (tmp_path / amc_name).write_bytes(amc)
        clip = check_clip_or_error(tmp_path / amc_name, ImportOptions(asf=str(tmp_path / asf_name)))
        assert clip is not None and clip.n_frames >= 3


@requires_shared
@_fuzz(50)
@given(data=st.data())
def test_bvh_importer_under_fuzzing(tmp_path, data):
    name, raw = data.draw(st.sampled_from(_bvh_sources()), label="source")
    path = tmp_path / name
    path.write_bytes(mutate(data, raw))
    check_clip_or_error(path)


# ---- ASF/AMC --------------------------------------------------------------------------------
def _crop_amc(raw: bytes, keep: int) -> bytes:
    """The header and the first ``keep`` frames of an AMC file."""
    lines = raw.split(b"\n")
    starts = [i for i, line in enumerate(lines) if line.strip().isdigit()]
    end = starts[keep] if len(starts) > keep else len(lines)
    return b"\n".join(lines[:end]) + b"\n"


def _amc_sources() -> list[tuple[str, bytes, str, bytes]]:
    hdm = SHARED_MOTIONS / "hdm05"
    cmu = SHARED_MOTIONS / "cmu_amc"
    hop = hdm / "amc" / "HDM_bk_hopBothLegs1hops_020_120.amc"
    cart = next(iter(sorted((cmu / "amc").glob("90_02*.amc"))))
    return [(hop.name, hop.read_bytes(), "HDM_bk.asf", (hdm / "asf" / "HDM_bk.asf").read_bytes()),
            (cart.name, _crop_amc(cart.read_bytes(), 20), "08.asf", (cmu / "asf" / "08.asf").read_bytes())]


@requires_shared
@_fuzz(50)
@given(data=st.data())
def test_asf_amc_importer_under_fuzzing(tmp_path, data):
    amc_name, amc, asf_name, asf = data.draw(st.sampled_from(_amc_sources()), label="source")
    if data.draw(st.booleans(), label="mutate the ASF"):
        asf = mutate(data, asf)
    else:
        amc = mutate(data, amc)
    (tmp_path / asf_name).write_bytes(asf)
    path = tmp_path / amc_name
    path.write_bytes(amc)
    try:
        with time_limit():
            clip = import_clip(path, options=ImportOptions(asf=str(tmp_path / asf_name)))
    except (MotionFormatError, NotMotionFile) as err:      # naming the AMC or its ASF
        assert str(path) in str(err) or str(tmp_path / asf_name) in str(err), str(err)
        return
    assert np.isfinite(clip.root_pos).all() and np.isfinite(clip.rot).all()
    assert clip.fps == CONTROL_FPS and clip.n_frames >= 1


# ---- AMASS .npz and our own clip files ------------------------------------------------------
def _walk_clip() -> Clip:
    from controller.motion.library import MotionLibrary
    lib, _ = MotionLibrary.load(None)
    return lib["humanoid3d_walk"]


@pytest.fixture(scope="module")
def amass_arrays() -> dict[str, np.ndarray]:
    """The built-in walk in AMASS's layout: (T, 72) axis-angles, (T, 3) trans, 30 fps."""
    clip = _walk_clip()
    T = clip.n_frames
    poses = Rotation.from_quat(clip.rot.reshape(-1, 4), scalar_first=True).as_rotvec().reshape(T, 72)
    return {"poses": poses, "trans": clip.root_pos.copy(), "mocap_framerate": np.float64(30.0),
            "betas": np.zeros(16), "gender": np.array("neutral")}


_ARRAY_EDITS = ["nan", "inf", "huge", "wrong_width", "flat", "empty", "scalar", "strings",
                "object", "ints", "complex", "bool", "drop", "rename", "rows"]
_FPS_VALUES = [0.0, -30.0, np.nan, np.inf, 1e-300, 1e300, 1e-7, np.array([]), np.array([30.0, 60.0]),
               np.array("abc"), np.array([[120.0]]), np.int64(120), True]


def _edit_arrays(data: st.DataObject, arrays: dict) -> dict:
    arrays = dict(arrays)
    for _ in range(data.draw(st.integers(1, 3), label="edits")):
        key = data.draw(st.sampled_from(sorted(arrays) + ["root_orient"]), label="key")
        if key == "mocap_framerate" and data.draw(st.booleans()):
            arrays[key] = data.draw(st.sampled_from(_FPS_VALUES))
            continue
        op = data.draw(st.sampled_from(_ARRAY_EDITS), label="edit")
        a = np.asarray(arrays.get(key, np.zeros((3, 3))))
        if op == "drop":
            arrays.pop(key, None)
        elif op == "rename":
            arrays[key + "_x"] = arrays.pop(key, a)
        elif op == "rows":
            arrays[key] = a[:data.draw(st.integers(0, 3))] if a.ndim else a
        else:
            arrays[key] = {
                "nan": lambda: np.where(np.ones_like(a, bool), np.nan, 0.0) if a.dtype.kind == "f" else a,
                "inf": lambda: a * np.inf if a.dtype.kind == "f" else a,
                "huge": lambda: a * 1e300 + 1e300 if a.dtype.kind == "f" else a,
                "wrong_width": lambda: a.reshape(len(a), -1)[:, :-1] if a.ndim and a.size else a,
                "flat": lambda: a.reshape(-1),
                "empty": lambda: np.zeros((0,) + a.shape[1:]),
                "scalar": lambda: np.float64(1.0),
                "strings": lambda: np.array(["x"] * max(a.size, 1)),
                "object": lambda: np.array([None, 1], dtype=object),
                "ints": lambda: a.astype(np.int64) if a.dtype.kind in "fi" else a,
                "complex": lambda: a.astype(complex) if a.dtype.kind in "fi" else a,
                "bool": lambda: np.ones(a.shape, bool),
            }[op]()
    return arrays


def _npz_bytes(arrays: dict) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def test_amass_source_imports(amass_arrays, tmp_path):
    path = tmp_path / "walk_poses.npz"
    path.write_bytes(_npz_bytes(amass_arrays))
    clip = check_clip_or_error(path)
    assert clip is not None and clip.n_frames == 38


@_fuzz(60)
@given(data=st.data())
def test_amass_importer_under_fuzzing(tmp_path, amass_arrays, data):
    if data.draw(st.booleans(), label="array-level"):
        raw = _npz_bytes(_edit_arrays(data, amass_arrays))
    else:
        raw = mutate(data, _npz_bytes(amass_arrays))
    path = tmp_path / "walk_poses.npz"
    path.write_bytes(raw)
    check_clip_or_error(path)


@pytest.fixture(scope="module")
def clip_arrays(tmp_path_factory) -> dict[str, np.ndarray]:
    path = tmp_path_factory.mktemp("clip") / "walk.npz"
    _walk_clip().save(path)
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


@_fuzz(50)
@given(data=st.data())
def test_clip_files_under_fuzzing(tmp_path, clip_arrays, data):
    """Our own ``.npz`` clips (the import cache and ``motion import`` write them)."""
    arrays = _edit_arrays(data, clip_arrays)
    if "rot" not in arrays or "root_pos" not in arrays or "fps" not in arrays:
        arrays.update({k: clip_arrays[k] for k in ("rot", "root_pos", "fps")
                       if k not in arrays and data.draw(st.booleans())})
    path = tmp_path / "walk.npz"
    path.write_bytes(_npz_bytes(arrays))
    check_clip_or_error(path, fps=None)


# ---- design JSON and CSV ----------------------------------------------------------------------
def _design_sources() -> list[bytes]:
    rng = np.random.default_rng(0)
    return [Design.default().to_json().encode(), Design.random(rng).to_json().encode(),
            json.dumps(Design.random(rng).as_flat()).encode()]


def _mutate_design_json(data: st.DataObject, raw: bytes) -> bytes:
    if not data.draw(st.booleans(), label="structural"):
        return mutate(data, raw)
    doc = json.loads(raw)
    key = data.draw(st.sampled_from(sorted(doc)))
    if isinstance(doc[key], dict) and doc[key] and data.draw(st.booleans()):
        inner = data.draw(st.sampled_from(sorted(doc[key])))
        doc[key][inner] = data.draw(st.sampled_from(_JSON_VALUES))
    else:
        doc[key] = data.draw(st.sampled_from(_JSON_VALUES))
    return json.dumps(doc).encode()


@_fuzz(150)
@given(data=st.data())
def test_design_json_under_fuzzing(tmp_path, data):
    path = tmp_path / "design.json"
    path.write_bytes(_mutate_design_json(data, data.draw(st.sampled_from(_design_sources()))))
    try:
        with time_limit():
            design = Design.load(path)
    except DesignError as err:
        assert str(err).startswith(str(path)), str(err)
        return
    values = design.array()
    assert np.isfinite(values).all()
    assert Design.from_json(design.to_json()) == design


def test_design_json_known_bad_values(tmp_path):
    """Numbers the fuzzer found to escape as OverflowError, ValueError and RecursionError."""
    path = tmp_path / "d.json"
    for text in ('{"weight": 1' + "0" * 400 + "}", '{"weight": ' + "9" * 5000 + "}",
                 "[" * 100_000 + "]" * 100_000, '{"gear": {"L_Knee": 1e999}}'):
        path.write_text(text)
        with pytest.raises(DesignError, match=re.escape(str(path))):
            Design.load(path)


def test_design_json_through_the_command_line(tmp_path):
    """``body --design FILE``: exit 2 and the file named, never a traceback."""
    from evo_design.cli import main
    cases = ["", "{", '{"weight": NaN}', '{"weight": 1' + "0" * 400 + "}", "[" * 50_000,
             '{"height": 1.25001}', b"\xff\xfe\x00".decode("latin-1")]
    for k, text in enumerate(cases):
        path = tmp_path / f"d{k}.json"
        path.write_text(text, encoding="latin-1")
        with contextlib.redirect_stderr(io.StringIO()) as err:
            assert main(["body", "--design", str(path), "--out", str(tmp_path / "out")]) == 2
        assert str(path) in err.getvalue() and "Traceback" not in err.getvalue()


@pytest.fixture(scope="module")
def designs_csv(tmp_path_factory) -> bytes:
    path = tmp_path_factory.mktemp("csv") / "designs.csv"
    rng = np.random.default_rng(1)
    write_designs_csv(path, [Design.default(), Design.random(rng), Design.random(rng)])
    return path.read_bytes()


_CSV_CELLS = [b"", b"nan", b"inf", b"-inf", b"1e400", b"abc", b'"1.0"', b'"', b"1,2", b"\x00",
              b"1" + b"0" * 400, b"9" * 5000, b"a" * 200_000, b"\r", b" 1.0 "]


@_fuzz(80)
@given(data=st.data())
def test_design_csv_under_fuzzing(tmp_path, designs_csv, data):
    raw = designs_csv
    if data.draw(st.booleans(), label="cell-level"):
        rows = [r.split(b",") for r in raw.split(b"\n")]
        for _ in range(data.draw(st.integers(1, 3))):
            i = data.draw(st.integers(0, len(rows) - 1))
            j = data.draw(st.integers(0, max(len(rows[i]) - 1, 0)))
            if rows[i]:
                rows[i][j] = data.draw(st.sampled_from(_CSV_CELLS))
        raw = b"\n".join(b",".join(r) for r in rows)
    else:
        raw = mutate(data, raw)
    path = tmp_path / "designs.csv"
    path.write_bytes(raw)
    try:
        with time_limit():
            rows = list(read_designs_csv(path))
    except DesignError as err:
        assert str(err).startswith(str(path)), str(err)
        return
    for row in rows:
        assert (row.design is None) != (row.error is None)
        if row.error is not None:
            assert row.error.startswith(f"{path}, line {row.line}"), row.error
        else:
            assert np.isfinite(row.design.array()).all()


def test_design_csv_known_bad_files(tmp_path):
    path = tmp_path / "designs.csv"
    for raw in (b"weight,height\n1.0," + b"a" * 200_000 + b"\n", b"weight\x00,height\n1,1\n",
                b"\xff\xfeweight\n", b"", b"\n\n", b'weight\n"1.0\n'):
        path.write_bytes(raw)
        try:
            rows = list(read_designs_csv(path))
        except DesignError as err:
            assert str(err).startswith(str(path))
        else:
            assert all(r.error is None or r.error.startswith(f"{path}, line") for r in rows)
