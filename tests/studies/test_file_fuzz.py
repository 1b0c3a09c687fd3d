"""Run files and sweep specs as a hostile user writes them: whatever the bytes or the values, a
file is either accepted or refused with a ParameterError (or another TdcontrolError) that names
what is wrong, never an internal error."""

import math
import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tdcontrol import _toml
from tdcontrol.cases import run_files as config
from tdcontrol.errors import ParameterError, TdcontrolError
from tdcontrol.studies import sweep

# -- the reader ----------------------------------------------------------------------------------


@pytest.mark.parametrize(("content", "message"), [
    (b"case = 1\n\xff\xfe = 2\n", "is not UTF-8 text (byte 0xff at offset 9)"),
    (b"x = " + b"[" * 1000 + b"]" * 1000 + b"\n", "nests tables or arrays more than 32 levels"),
    (b"x = " + b"[" * 40 + b"]" * 40 + b"\n", "nests tables or arrays more than 32 levels"),
    (b"a = 1\na = 2\n", "is not valid TOML: Cannot overwrite a value (at line 2, column 6)"),
])
def test_bad_files_are_parameter_errors(tmp_path, content, message):
    path = tmp_path / "spec.toml"
    path.write_bytes(content)
    for load in (sweep.load_spec, config.from_file):
        with pytest.raises(ParameterError, match=message.replace("(", r"\(").replace(
                ")", r"\)").replace("[", r"\[")):
            load(path)


def test_a_huge_file_is_refused_unread(tmp_path):
    path = tmp_path / "big.toml"
    path.write_bytes(b"# " + b"x" * _toml.MAX_TOML_BYTES + b"\n")
    with pytest.raises(ParameterError, match=r"is larger than 4 MiB"):
        sweep.load_spec(path)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_a_fifo_or_a_device_is_refused_without_blocking(tmp_path):
    """Opening a FIFO for reading waits for a writer: a run file or a sweep spec that is one
    used to hang the command."""
    fifo = tmp_path / "spec.toml"
    os.mkfifo(fifo)
    for load in (sweep.load_spec, config.from_file):
        with pytest.raises(ParameterError, match="spec.toml is a FIFO \\(named pipe\\), not a "
                                                 "regular file; a TOML file is a regular file"):
            load(fifo)
    if os.path.exists("/dev/zero"):
        with pytest.raises(ParameterError, match="is a character device, not a regular file"):
            _toml.read_toml("/dev/zero", "fuzz")


def test_brackets_inside_strings_do_not_count_as_nesting(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text('case = 1\nlabel = "ok"\n[controller]\nname = "antsm"\n# ' + "[" * 100 + "\n")
    assert config.from_file(path).controller.name == "antsm"


@settings(max_examples=200, deadline=None)
@given(raw=st.binary(max_size=200) | st.text(max_size=200).map(str.encode))
def test_fuzz_arbitrary_bytes_are_read_or_refused(tmp_path_factory, raw):
    path = tmp_path_factory.mktemp("toml") / "f.toml"
    path.write_bytes(raw)
    try:
        data = _toml.read_toml(path, "fuzz")
    except ParameterError as exc:
        assert str(exc).startswith("fuzz: ")
    else:
        assert isinstance(data, dict)


# -- run files -----------------------------------------------------------------------------------

_scalar = st.one_of(
    st.integers(min_value=-10**30, max_value=10**30), st.floats(allow_nan=True), st.booleans(),
    st.text(max_size=6), st.sampled_from(["antsm", "tdc", "ntsm", "cntsm", "A", "B", "sine",
                                          "step", "quintic", "two-link", "none"]),
    st.sampled_from([0, 1, 2, 3, 1e-3, 1e300, -1.0, 10**400]),
)
_value = st.recursive(_scalar, lambda inner: st.lists(inner, max_size=3), max_leaves=6)
_RUN_KEYS = {
    "run": ["duration", "dt", "substeps", "seed", "velocity", "windows"],
    "controller": ["name", "eta", "M_bar", "k", "a", "L", "tau_max", "switching", "phi"],
    "plant": ["kind", "payload", "payload_time", "m1", "l1"],
    "trajectory": ["kind", "times", "points", "points_deg", "amplitude", "frequency"],
    "disturbance": ["kind", "amplitude", "frequency", "parts", "time", "value"],
    "noise": ["sigma", "power", "variant", "sample_time"],
}
_run_doc = st.fixed_dictionaries(
    {}, optional={"case": _scalar, "label": _scalar, **{
        section: st.dictionaries(st.sampled_from(keys), _value, max_size=3)
        for section, keys in _RUN_KEYS.items()}})


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(doc=_run_doc)
@pytest.mark.slow
def test_fuzz_run_files_are_accepted_or_refused_by_name(doc):
    try:
        cfg = config.from_document(doc)
    except TdcontrolError:
        return
    assert cfg.controller.n == cfg.plant.n


# -- sweep specs ---------------------------------------------------------------------------------

_PARAMS = ["eta", "rho1", "K_max", "k", "duration", "adaptive", "switching", "noise_variant"]
_spec_doc = st.fixed_dictionaries(
    {"fixed": st.just({"duration": 0.01})},
    optional={
        "sweep": st.dictionaries(st.sampled_from(["name", "case", "controller", "chunk_size"]),
                                 _scalar, max_size=3),
        "grid": st.dictionaries(st.sampled_from(_PARAMS[:4] + _PARAMS[5:]),
                                st.lists(_value, max_size=3) | _scalar, max_size=2),
        "random": st.fixed_dictionaries({"samples": st.sampled_from([1, 2, 0, True]),
                                         "params": st.dictionaries(
                                             st.sampled_from(["rho2", "beta"]),
                                             st.dictionaries(st.sampled_from(
                                                 ["low", "high", "log", "choices"]),
                                                 _value, max_size=3), max_size=2)}),
        "monte_carlo": st.dictionaries(st.sampled_from(["runs", "seed", "draws", "amplitude"]),
                                       _value, max_size=2),
    })


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(doc=_spec_doc)
def test_fuzz_sweep_specs_are_accepted_or_refused_by_name(doc):
    try:
        spec = sweep.SweepSpec.from_dict(doc)
    except TdcontrolError:
        return
    runs = spec.runs()
    assert [r["run"] for r in runs] == list(range(spec.n_runs))
    for key, values in spec.grid.items():
        assert len({type(x) for x in values}) == 1, key


@pytest.mark.parametrize("doc", [
    {"random": {"samples": 1, "params": {"rho2": {"choices": [10 ** 400]}}}},  # TOML integers
    {"fixed": {"rho2": [1.0, -10 ** 400]}},
    {"fixed": {"substeps": math.inf}},
])
def test_numbers_a_float_cannot_hold_are_refused_by_name(doc):
    doc = {**doc, "fixed": {"duration": 0.01, **doc.get("fixed", {})}}
    with pytest.raises(ParameterError, match=r"SweepSpec\.\w+.*(rho2|substeps)"):
        sweep.SweepSpec.from_dict(doc)
