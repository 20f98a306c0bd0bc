"""Spec fuzzing: malformed and adversarial task files give one itascc error at file:line:col.

The real specs are read into a tree of plain scalars, mutated by hypothesis (keys deleted,
values of the wrong type, huge / NaN / infinite numbers, names that are not C identifiers or
try to inject C, cyclic frame references, duplicates, deep nesting, YAML tags) and written
back as YAML; text-level mutations add duplicate keys, truncation, binary garbage and empty
files. Each case must compile (analyse) cleanly or raise an ``ItasccError`` whose message
starts with ``file:line:col:``; any other exception is a failure. A few cases run the full
compile (gcc included) into a folder that must be left exactly as it was after a failure.
"""

from __future__ import annotations

import copy
import json
import os
import re
import shutil
from pathlib import Path

import pytest
import yaml
from conftest import SPECS
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import itascc
from itascc.errors import ItasccError, ModelError, SpecError
from itascc.spec import expr as ex
from itascc.spec.parse import _expr
from itascc.spec.yamlsrc import load_yaml

BASES = {name: (SPECS / f"{name}.yaml").read_text()
         for name in ("contour_following", "laser_tracing")}
FAST = settings(derandomize=True, deadline=None, max_examples=120,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


# ------------------------------------------------------------------ spec text <-> tree


class Raw(str):
    """A scalar written as is (a YAML tag, an anchor, a number in a special form)."""


def _tree(node: yaml.Node):
    if isinstance(node, yaml.MappingNode):
        return {k.value: _tree(v) for k, v in node.value}
    if isinstance(node, yaml.SequenceNode):
        return [_tree(v) for v in node.value]
    return Raw(node.value) if node.style is None else str(node.value)


def tree_of(text: str):
    return _tree(yaml.compose(text, Loader=yaml.SafeLoader))


_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_./]*\Z")


def _scalar(x) -> str:
    if isinstance(x, Raw):
        # a plain scalar, unless a comma or '#' would end it early (tags and anchors as is)
        return json.dumps(str(x)) if ("," in x or "#" in x) and not x.startswith(("!", "&")) \
            else str(x)
    if isinstance(x, bool):
        return "true" if x else "false"
    if x is None:
        return "null"
    return json.dumps(x)  # a quoted string (YAML double quotes take JSON escapes)


def _key(k: str) -> str:
    return k if _KEY.match(k) else json.dumps(k)


def _flow(x) -> str:
    if isinstance(x, dict):
        return " {" + ", ".join(f"{_key(k)}:{_flow(v)}" for k, v in x.items()) + "}"
    if isinstance(x, list):
        return " [" + ", ".join(_flow(v).lstrip() for v in x) + "]"
    return " " + _scalar(x)


def dump(x: dict, indent: int = 0) -> str:
    """Block mappings, one key a line (errors get distinct lines); lists of mappings one item
    a line; everything below in flow style."""
    pad = "  " * indent
    lines = []
    for k, v in x.items():
        if isinstance(v, dict) and v:
            lines += [f"{pad}{_key(k)}:", dump(v, indent + 1)]
        elif isinstance(v, list) and any(isinstance(i, (dict, list)) for i in v):
            lines += [f"{pad}{_key(k)}:", *(f"{pad}  -{_flow(i)}" for i in v)]
        else:
            lines.append(f"{pad}{_key(k)}:{_flow(v)}")
    return "\n".join(lines)


def spec_text(tree) -> str:
    return dump(tree) + "\n"


# ------------------------------------------------------------------ mutations

BAD_NAMES = ['x; system("rm -rf /")', "1abc", "__builtins__", "_PyInit", "return", "int",
             "pi", "world", "q", "nominal", "sin", "a" * 65, "a" * 300, "caf\u00e9",
             "\u30ed\u30dc\u30c3\u30c8", "a b", "a-b", "a.b", "", "*/ int x; /*", "x\ny",
             "${HOME}", "%s%n", "null", "NULL", "casadi", "PyInit", "main", "a\\b"]
BAD_SCALARS = [Raw(s) for s in ("1e308", "1e309", "-1e309", "1e-320", ".nan", ".inf", "-.inf",
                                "nan", "inf", "NaN", "0", "-1", "-0.0", "1_000", "0x1F", "0o17",
                                "1:20", "true", "no", "on", "null", "~", "''", "1/0", "pi/0",
                                "10^400", "sqrt(-1)", "log(0)", "acos(2)", "exp(1000)",
                                "9" * 400, "2**1024", "-(-(-(1)))", "(((1)))", "1e308*10",
                                "!!python/object:os.system ls", "!!python/name:os.system",
                                "!!binary aGVsbG8=", "!!int 3", "!!float x", "!!str 1",
                                "!!timestamp 2001-12-14", "!!set {a: null}", "&a 1", "*a",
                                "!!python/object/apply:os.system [ls]", "<<")]
HUGE_LISTS = [[Raw("1e308")] * 3, [Raw(".nan")] * 3, list(range(100)), [], [[]], [{}],
              [Raw("1")] * 2000]


def _deep(n: int):
    x: object = Raw("1")
    for i in range(n):
        x = [x] if i % 2 else {"k": x}
    return x


REPLACEMENTS = st.one_of(
    st.sampled_from(BAD_SCALARS),
    st.sampled_from(BAD_NAMES),
    st.sampled_from(HUGE_LISTS),
    st.sampled_from([{}, {"": Raw("1")}, {"x": {"y": {"z": []}}}, _deep(30), _deep(70)]),
    st.floats(allow_nan=True, allow_infinity=True).map(lambda f: Raw(repr(f))),
    st.integers(min_value=-10**30, max_value=10**30).map(lambda i: Raw(str(i))),
    st.text(max_size=12).map(str),
)


def _paths(x, prefix=()):
    """Every (path, value) of the tree, root first."""
    yield prefix, x
    if isinstance(x, dict):
        for k, v in x.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from _paths(v, (*prefix, i))


def _get(x, path):
    for p in path:
        x = x[p]
    return x


def _frames_cycle(tree, data) -> None:
    frames = tree.get("frames")
    if not isinstance(frames, dict) or not frames:
        return
    names = list(frames)
    a = data.draw(st.sampled_from(names), label="frame a")
    b = data.draw(st.sampled_from(names), label="frame b")
    for x, y in ((a, b), (b, a)):
        if isinstance(frames[x], dict):
            frames[x]["on"] = Raw(y)


def mutate(tree, data) -> None:
    """One mutation at a drawn place of the tree (in place)."""
    paths = [p for p, _ in _paths(tree) if p]
    path = data.draw(st.sampled_from(paths), label="path")
    parent, last = _get(tree, path[:-1]), path[-1]
    op = data.draw(st.sampled_from(["delete", "replace", "rename", "wrap", "unwrap",
                                    "duplicate", "cycle", "copy_name"]), label="op")
    if op == "delete":
        del parent[last]
    elif op == "replace":
        parent[last] = copy.deepcopy(data.draw(REPLACEMENTS, label="value"))
    elif op == "rename" and isinstance(parent, dict):
        new = data.draw(st.one_of(st.sampled_from(BAD_NAMES), st.sampled_from(list(parent))),
                        label="new key")
        items = [(new if k == last else k, v) for k, v in parent.items()]
        parent.clear()
        parent.update(items)
    elif op == "wrap":
        parent[last] = data.draw(st.sampled_from([[parent[last]], {"x": parent[last]}]))
        parent[last] = copy.deepcopy(parent[last])
    elif op == "unwrap":
        v = parent[last]
        if isinstance(v, dict) and v:
            parent[last] = next(iter(v.values()))
        elif isinstance(v, list) and v:
            parent[last] = v[0]
    elif op == "duplicate" and isinstance(parent, list):
        parent.insert(last, copy.deepcopy(parent[last]))
    elif op == "cycle":
        _frames_cycle(tree, data)
    elif op == "copy_name" and isinstance(parent, dict):
        # a name from elsewhere in the file, in a namespace where it may clash
        names = [p[-1] for p in paths if isinstance(p[-1], str)]
        new = data.draw(st.sampled_from(names), label="clashing name")
        parent[new] = copy.deepcopy(parent[last])


def _duplicate_line(text: str, data) -> str:
    lines = text.splitlines()
    i = data.draw(st.integers(0, len(lines) - 1), label="line")
    return "\n".join([*lines[:i + 1], lines[i], *lines[i + 1:]]) + "\n"


def _truncate(text: str, data) -> str:
    return text[:data.draw(st.integers(0, len(text)), label="cut")]


def _splice(text: str, data) -> str:
    i = data.draw(st.integers(0, len(text)), label="at")
    junk = data.draw(st.one_of(
        st.text(max_size=20),
        st.sampled_from(["\t", "\x00", "{", "[", "]", "}", ": :", "- -", "&x", "*x", "!!",
                         "%YAML 1.1\n", "---\n", "...\n", "\ufeff", "'", '"', "#", "|", ">",
                         "? ", "<<: *x", "\r", "\u2028"])), label="junk")
    return text[:i] + junk + text[i:]


TEXT_MUTATIONS = {"duplicate_line": _duplicate_line, "truncate": _truncate, "splice": _splice}


# ------------------------------------------------------------------ the oracle


def write_spec(folder: Path, content: str | bytes, name: str = "task.yaml") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    robots = folder / "robots"
    if not robots.exists():
        shutil.copytree(SPECS / "robots", robots)
    p = folder / name
    if isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content, encoding="utf-8", errors="surrogatepass")
    return p


def check_error(e: ItasccError, path: Path) -> None:
    """One itascc error, located in the spec (or a file it names), message file:line:col."""
    msg = str(e)
    assert e.location is not None, f"error without a location: {msg}"
    assert e.location.line >= 1 and e.location.column >= 1, msg
    assert msg.startswith(f"{e.location.file}:{e.location.line}:{e.location.column}: "), msg
    assert Path(e.location.file).resolve() == path.resolve() or e.location.file == str(path), msg
    assert "Traceback" not in msg, msg


def analyse_ok_or_located(path: Path) -> ItasccError | None:
    try:
        itascc.analyse(path)
    except ItasccError as e:
        check_error(e, path)
        return e
    return None  # any other exception propagates: a failure


# ------------------------------------------------------------------ property tests


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzzspec")


@pytest.mark.parametrize("base", sorted(BASES))
def test_round_trip_of_the_tree_compiles(folder, base):
    """The mutation machinery itself: the unmutated tree, written back, analyses cleanly."""
    p = write_spec(folder, spec_text(tree_of(BASES[base])), f"{base}.yaml")
    assert analyse_ok_or_located(p) is None


@pytest.mark.parametrize("base", sorted(BASES))
@FAST
@given(data=st.data())
def test_structural_mutations(folder, base, data):
    tree = tree_of(BASES[base])
    for _ in range(data.draw(st.integers(1, 3), label="mutations")):
        mutate(tree, data)
    analyse_ok_or_located(write_spec(folder, spec_text(tree)))


@pytest.mark.parametrize("base", sorted(BASES))
@settings(FAST, max_examples=60)
@given(data=st.data())
def test_text_mutations(folder, base, data):
    text = BASES[base]
    kind = data.draw(st.sampled_from(sorted(TEXT_MUTATIONS)), label="kind")
    analyse_ok_or_located(write_spec(folder, TEXT_MUTATIONS[kind](text, data)))


@settings(FAST, max_examples=40)
@given(raw=st.binary(max_size=200))
def test_binary_garbage(folder, raw):
    p = write_spec(folder, raw)
    e = analyse_ok_or_located(p)
    assert isinstance(e, SpecError)


@settings(FAST, max_examples=300)
@given(text=st.one_of(
    st.text(max_size=60),
    st.text(alphabet="()+-*/^,. 0123456789eEpiabsqrtxyz_", max_size=60),
    st.lists(st.sampled_from(["(", ")", "+", "-", "*", "/", "^", "**", ",", "1", "1e400", "x",
                              "sin", "atan2", "pi", ".", "e", " "]), max_size=40).map("".join)))
def test_expression_parser_raises_only_syntax_errors(text):
    try:
        node = ex.parse(text)
    except ex.ExprSyntaxError as e:
        assert 0 <= e.offset <= len(text)
        return
    ex.names(node)


def _ast():
    leaf = st.one_of(st.floats(allow_nan=False, allow_infinity=False).map(repr),
                     st.sampled_from(["pi", "x", "R", "1e308", "0"]))
    return st.recursive(leaf, lambda kid: st.one_of(
        st.tuples(kid, st.sampled_from(["+", "-", "*", "/", "^", "**"]), kid).map(
            lambda t: f"({t[0]} {t[1]} {t[2]})"),
        st.tuples(st.sampled_from(sorted(ex.FUNCTIONS)), st.lists(kid, min_size=1, max_size=3))
        .map(lambda t: f"{t[0]}({', '.join(t[1])})"),
        kid.map(lambda k: f"-{k}")), max_leaves=12)


@settings(FAST, max_examples=200)
@given(text=_ast())
def test_constant_expressions_give_finite_numbers_or_spec_errors(folder, text):
    """Random expression trees as constants and desired values: a finite number or one
    located SpecError (never ZeroDivisionError, OverflowError, a NaN let through)."""
    tree = tree_of(BASES["laser_tracing"])
    tree["constants"] = {"c": Raw(text)}
    tree["constraints"][2]["equal"] = Raw(text)
    p = write_spec(folder, spec_text(tree))
    try:
        itascc.parse_spec(p)
    except SpecError as e:
        check_error(e, p)


def test_expr_wrapper_turns_syntax_errors_into_located_spec_errors(tmp_path):
    node = load_yaml(tmp_path / "x.yaml", "a: 1 + (2 *\n").as_map().req("a")
    with pytest.raises(SpecError) as e:
        _expr(node, "a test")
    check_error(e.value, tmp_path / "x.yaml")


# ------------------------------------------------------------------ hand-written cases

LT = BASES["laser_tracing"]
CF = BASES["contour_following"]
URDF = "urdf: robots/ur5.urdf"
SPOT_X = "spot_x: x_s "
# name -> (base text, replaced, replacement, error class or None for "compiles", fragment)
HAND = {
    "urdf_nul_byte": (LT, URDF, 'urdf: "robots/ur5\\0.urdf"', SpecError,
                      "not a usable file name"),
    "urdf_name_too_long": (LT, URDF, "urdf: " + "a" * 5000, SpecError, "not a usable file name"),
    "urdf_folder": (LT, URDF, "urdf: robots", SpecError, "URDF file not found"),
    "urdf_dev_null": (LT, URDF, "urdf: /dev/null", SpecError, "URDF file not found"),
    "constant_div0": (LT, "q_nominal: [0,", "q_nominal: [pi/0,", SpecError, "has no value"),
    "constant_complex": (LT, "q_nominal: [0,", "q_nominal: [(-1)^0.5,", SpecError,
                         "not a finite real number"),
    "output_div0": (LT, SPOT_X, "spot_x: x_s / 0 ", ModelError, "its value is not finite"),
    "output_log0": (LT, SPOT_X, "spot_x: log(x_s) ", ModelError, "its value is not finite"),
    "output_overflow": (LT, SPOT_X, "spot_x: x_s * 1e308 * 1e308 ", ModelError,
                        "its value is not finite"),
    "output_kink_at_0": (LT, SPOT_X, "spot_x: sqrt(arm.wrist_3_joint) ", ModelError,
                         "its Jacobian is not finite"),
    "measurement_nan": (LT, "{expr: d_s,", "{expr: sqrt(-1) * d_s,", ModelError,
                        "its value is not finite"),
    "sigma0_squared_overflows": (LT, "sigma0: [0.02,", "sigma0: [1e308,", SpecError,
                                 "number out of range"),
    "gain_huge": (LT, "equal: 0.35, gain: 2.0", "equal: 0.35, gain: 1e200", SpecError,
                  "number out of range"),
    "q_nominal_expression_huge": (LT, "q_nominal: [0,", "q_nominal: [10^13,", SpecError,
                                  "number out of range"),
    "sigma_denormal": (LT, "sigma: 0.0005", "sigma: 1e-320", SpecError, "too small"),
    "qp_max_iter_negative": (LT, "\nmeasurements:", "\ncontrol: {qp_max_iter: -5}\n"
                             "measurements:", SpecError, "from 1 to 1000000"),
    "qp_max_iter_huge": (LT, "\nmeasurements:", "\ncontrol: {qp_max_iter: 1e11}\n"
                         "measurements:", SpecError, "from 1 to 1000000"),
    "regain_after_huge": (LT, "\nmeasurements:", "\nestimation: {regain_after: 1e10}\n"
                          "measurements:", SpecError, "from 0 to 1000000000"),
    "tag_python_object": (LT, "task: laser_tracing", 'task: !!python/object/apply:os.system '
                          '["echo pwned"]', SpecError, "YAML tag"),
    "tag_python_name_key": (LT, "spot_x: x_s", "!!python/name:os.system spot_x: x_s", SpecError,
                            "YAML tag"),
    "tag_on_a_mapping": (LT, "robots:\n", "robots: !!python/object:collections.OrderedDict\n",
                         SpecError, "YAML tag"),
    "tag_custom": (LT, "task: laser_tracing", "task: !foo laser_tracing", SpecError, "YAML tag"),
    "tag_binary": (LT, "task: laser_tracing", "task: !!binary bGFzZXI=", SpecError, "YAML tag"),
    "root_null": (LT, LT, "null\n", SpecError, "the document: expected a mapping"),
}


def hand_text(name: str) -> str:
    base, old, new = HAND[name][:3]
    assert old in base, name
    return base.replace(old, new)


@pytest.mark.parametrize("name", sorted(HAND))
def test_hand_written_cases(folder, name):
    cls, fragment = HAND[name][3:]
    p = write_spec(folder, hand_text(name))
    e = analyse_ok_or_located(p)
    if cls is None:
        assert e is None
    else:
        assert type(e) is cls and fragment in e.message, (name, e)


# ------------------------------------------------------------------ full compiles (gcc)


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and not p.name.endswith(".lock")}


def test_spec_file_name_of_any_bytes_compiles(tmp_path):
    """The spec's file name is the only file-derived text in the C (a comment): a newline,
    '*', '#' or bytes that are not UTF-8 in it (UnicodeEncodeError before) are neutralised."""
    name = os.fsdecode(b"x\xff*\n#error injected \xc3(.yaml")
    p = write_spec(tmp_path, LT, name)
    res = itascc.compile(p, tmp_path / "out")
    first = (res.path / "laser_tracing_module.c").read_bytes().split(b"\n", 1)[0]
    assert first.startswith(b"/* Generated by itascc") and b"from x????error?injected" in first
    assert itascc.load(res.path).outputs(LT_Q, [0, 0, 0]).shape == (11,)


LT_Q = [0, -1.5707963, 1.5707963, -1.5707963, -1.5707963, 0]


@pytest.mark.parametrize("name", ["output_div0", "tag_python_object", "constant_div0",
                                  "qp_max_iter_negative"])
def test_failed_compile_leaves_the_output_folder_as_it_was(tmp_path, name):
    """A spec that fails at any stage writes nothing into ``out``: neither into an empty
    folder nor over a task compiled there before."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("a file that was there before")
    before = _snapshot(out)
    p = write_spec(tmp_path, hand_text(name))
    with pytest.raises(ItasccError) as e:
        itascc.compile(p, out)
    check_error(e.value, p)
    assert _snapshot(out) == before
    assert not [q for q in out.iterdir() if q.name.startswith(".laser_tracing.tmp")]


@settings(FAST, max_examples=6)
@given(data=st.data())
def test_full_compile_of_mutated_specs(tmp_path_factory, data):
    """A few structural mutants through gcc: built, or an error and ``out`` unchanged."""
    tmp = tmp_path_factory.mktemp("full")
    tree = tree_of(LT)
    mutate(tree, data)
    p = write_spec(tmp, spec_text(tree))
    out = tmp / "out"
    out.mkdir()
    try:
        res = itascc.compile(p, out)
    except ItasccError as e:
        check_error(e, p)
        assert _snapshot(out) == {}
        assert list(out.iterdir()) in ([], [out / ".laser_tracing.lock"]) or all(
            q.name.endswith(".lock") for q in out.iterdir())
    else:
        assert (res.path / "manifest.json").is_file()
