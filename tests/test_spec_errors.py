"""Bad specs fail with one clear itascc error at file:line:column, naming the bad value and,
where there is a list, the valid choices."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from conftest import SPECS

import itascc
from itascc.errors import KinematicsError, ModelError, SpecError
from itascc.spec.parse import parse_spec

BASE = (SPECS / "laser_tracing.yaml").read_text()


def write(tmp_path: Path, text: str, name: str = "task.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    (tmp_path / "robots").mkdir(exist_ok=True)
    urdf = tmp_path / "robots" / "ur5.urdf"
    if not urdf.exists():
        urdf.write_text((SPECS / "robots" / "ur5.urdf").read_text())
    return p


def line_of(text: str, needle: str) -> int:
    for i, line in enumerate(text.splitlines(), 1):
        if needle in line:
            return i
    raise AssertionError(needle)


def col_of(text: str, needle: str, sub: str | None = None) -> int:
    line = text.splitlines()[line_of(text, needle) - 1]
    return line.index(sub if sub is not None else needle) + 1


def test_base_spec_parses():
    spec = parse_spec(SPECS / "laser_tracing.yaml")
    assert spec.name == "laser_tracing"
    assert [o.name for o in spec.outputs][:5] == ["spot_x", "spot_y", "distance", "tilt_x",
                                                   "tilt_y"]
    assert len(spec.constraints) == 5 + 6  # the q group expands to one row per joint


def test_unknown_frame_names_file_line_and_choices(tmp_path):
    text = BASE.replace("o2: laser", "o2: lazer")
    p = write(tmp_path, text)
    with pytest.raises(SpecError) as e:
        parse_spec(p)
    err = e.value
    assert err.location.file == str(p)
    assert err.location.line == line_of(text, "o2: lazer")
    assert err.location.column == col_of(text, "o2: lazer", "lazer")
    assert err.value == "lazer"
    assert "laser" in err.choices and "plane" in err.choices
    assert str(err).startswith(f"{p}:{err.location.line}:{err.location.column}: ")
    assert "unknown frame 'lazer'" in str(err)


def test_undeclared_symbol_points_at_its_column(tmp_path):
    text = BASE.replace("spot_y: y_s", "spot_y: 2 * y_ss + x_s")
    p = write(tmp_path, text)
    with pytest.raises(SpecError) as e:
        parse_spec(p)
    assert e.value.location.line == line_of(text, "spot_y: 2 * y_ss")
    assert e.value.location.column == col_of(text, "spot_y: 2 * y_ss", "y_ss")
    assert "undeclared name 'y_ss'" in str(e.value)
    assert "y_s" in e.value.choices


def test_undeclared_symbol_in_motion_amount(tmp_path):
    text = BASE.replace("- {tx: x_s}", "- {tx: x_sz}")
    p = write(tmp_path, text)
    with pytest.raises(SpecError, match=r"undeclared name 'x_sz'") as e:
        parse_spec(p)
    assert e.value.location.line == line_of(text, "{tx: x_sz}")


def test_non_minimal_feature_coordinates_too_few(tmp_path):
    text = BASE.replace("psi_s: 0.0, ", "").replace(", psi_s]", ", 0.0]")
    p = write(tmp_path, text)
    with pytest.raises(SpecError, match=r"loops.spot: a loop needs exactly 6 feature "
                                        r"coordinates.*got 5") as e:
        parse_spec(p)
    assert e.value.location.line == line_of(text, "features: {x_s")


def test_non_minimal_feature_coordinates_degenerate_jf(tmp_path):
    # x_s slides along the plane's x twice, y_s no more: six coordinates, rank five
    text = BASE.replace("- {ty: y_s}", "- {tx: y_s}")
    p = write(tmp_path, text)
    with pytest.raises(ModelError) as e:
        itascc.compile(p, tmp_path / "out")
    msg = str(e.value)
    assert "loop spot: J_f is singular" in msg and "rank 5 of 6" in msg
    assert set(e.value.value) == {"x_s", "y_s"}
    assert e.value.location.line == line_of(text, "  spot:")
    assert not (tmp_path / "out" / "laser_tracing").exists()


def test_unused_feature_coordinate(tmp_path):
    text = BASE.replace("{euler_zxy: [theta_s, phi_s, psi_s]}", "{euler_zxy: [theta_s, phi_s, 0]}")
    with pytest.raises(SpecError, match="'psi_s' is declared but not used"):
        parse_spec(write(tmp_path, text))


@pytest.mark.parametrize("bad, pattern", [
    ("task: laser_tracing\nrobots: [unclosed\n", r"invalid YAML"),
    ("task: laser_tracing\n  bad indent: 1\n", r"invalid YAML"),
    ("", r"the file is empty"),
    ("- 1\n- 2\n", r"expected a mapping"),
])
def test_bad_yaml(tmp_path, bad, pattern):
    p = write(tmp_path, bad)
    with pytest.raises(SpecError, match=pattern) as e:
        parse_spec(p)
    assert re.match(rf"{re.escape(str(p))}:\d+:\d+: ", str(e.value))


def test_bad_yaml_location_is_the_problem(tmp_path):
    text = BASE.replace("  plane: {on: world, xyz: [0.5, 0.1, 0.0]}",
                        "  plane: {on: world, xyz: [0.5, 0.1, 0.0]")
    p = write(tmp_path, text)
    with pytest.raises(SpecError, match="invalid YAML") as e:
        parse_spec(p)
    assert e.value.location.line >= line_of(text, "  plane: {on: world")


def test_duplicate_key(tmp_path):
    text = BASE.replace("  spot_y: y_s\n", "  spot_y: y_s\n  spot_x: x_s\n")
    p = write(tmp_path, text)
    with pytest.raises(SpecError, match=r"duplicate key 'spot_x' \(first given at line "
                                        rf"{line_of(text, 'spot_x: x_s')}\)"):
        parse_spec(p)


def test_unknown_key_lists_valid_keys(tmp_path):
    text = BASE.replace("    o2: laser\n", "    o2: laser\n    f3: laser\n")
    with pytest.raises(SpecError, match=r"unknown key 'f3'") as e:
        parse_spec(write(tmp_path, text))
    assert "o1_to_f1" in e.value.choices


@pytest.mark.parametrize("name", ["laser-tracing", "1task", "int", "x); system(\"rm\"", "_x",
                                  "a" * 41])
def test_task_name_must_be_a_c_identifier(tmp_path, name):
    text = BASE.replace("task: laser_tracing", f"task: '{name}'")
    with pytest.raises(SpecError, match="not usable as a C identifier"):
        parse_spec(write(tmp_path, text))


def test_names_that_are_not_identifiers(tmp_path):
    text = BASE.replace("spot_x: x_s", "'spot x': x_s")
    with pytest.raises(SpecError, match="output name 'spot x' is not a valid name"):
        parse_spec(write(tmp_path, text))


def test_cyclic_frames(tmp_path):
    text = BASE.replace("plane: {on: world,", "plane: {on: laser2,").replace(
        "  laser: {on: arm/tool0", "  laser2: {on: plane}\n  laser: {on: arm/tool0")
    with pytest.raises(SpecError, match=r"the frames form a cycle: plane -> laser2 -> plane"):
        parse_spec(write(tmp_path, text))


def test_unknown_link_is_a_kinematics_error_with_choices(tmp_path):
    text = BASE.replace("arm/tool0", "arm/tool9")
    with pytest.raises(KinematicsError, match="no link 'tool9'") as e:
        itascc.compile(write(tmp_path, text), tmp_path / "out")
    assert "tool0" in e.value.choices


def test_unknown_joint(tmp_path):
    text = BASE.replace("wrist_3_joint]", "wrist_4_joint]")
    with pytest.raises(KinematicsError, match="no movable joint 'wrist_4_joint'"):
        itascc.compile(write(tmp_path, text), tmp_path / "out")


def test_unknown_function_in_expression(tmp_path):
    text = BASE.replace("distance: d_s", "distance: sine(d_s)")
    p = write(tmp_path, text)
    with pytest.raises(SpecError, match=r"unknown function 'sine'") as e:
        parse_spec(p)
    assert e.value.location.column == col_of(text, "distance: sine", "sine")


def test_constraint_on_unknown_output(tmp_path):
    text = BASE.replace("{output: spot_y,", "{output: spot_z,")
    with pytest.raises(SpecError, match="unknown output 'spot_z'") as e:
        parse_spec(write(tmp_path, text))
    assert "spot_y" in e.value.choices and "q" in e.value.choices


def test_rate_constraint_has_no_gain(tmp_path):
    text = BASE.replace("{output: spot_y, equal: 0.0, gain: 2.0}",
                        "{output: spot_y, rate: 0.01, gain: 2.0}")
    with pytest.raises(SpecError, match="velocity level only"):
        parse_spec(write(tmp_path, text))


def test_non_finite_and_wrong_type_numbers(tmp_path):
    with pytest.raises(SpecError, match="numbers must be finite"):
        parse_spec(write(tmp_path, BASE.replace("sigma: 0.0005", "sigma: .inf")))
    with pytest.raises(SpecError, match="expected a number, got 'small'"):
        parse_spec(write(tmp_path, BASE.replace("sigma: 0.0005", "sigma: small")))
    with pytest.raises(SpecError, match="must be > 0"):
        parse_spec(write(tmp_path, BASE.replace("sigma: 0.0005", "sigma: -1")))


def test_yaml_1_1_keys_are_names(tmp_path):
    # `on` would be the boolean True as a YAML 1.1 key; here it is the name it reads as
    spec = parse_spec(write(tmp_path, BASE))
    assert spec.frames[0].parent == "world"


def test_alias_bomb_is_bounded(tmp_path):
    bomb = "a: &a [x, x, x, x, x, x, x, x, x, x]\n"
    for i in range(1, 9):
        bomb += f"{'b' * i}: &{'b' * i} [*{'b' * (i - 1) if i > 1 else 'a'}" \
                f"{', *' + ('b' * (i - 1) if i > 1 else 'a')}" * 1 + "]\n"
    bomb_text = "task: t\n" + "\n".join(
        [f"l0: &l0 [{', '.join(['x'] * 10)}]"]
        + [f"l{i}: &l{i} [{', '.join([f'*l{i-1}'] * 10)}]" for i in range(1, 8)])
    with pytest.raises(SpecError, match="more than .* nodes"):
        parse_spec(write(tmp_path, bomb_text))


def test_cli_prints_location_and_exits_1(tmp_path, capsys):
    from itascc.cli import main

    text = BASE.replace("o2: laser", "o2: lazer")
    p = write(tmp_path, text)
    assert main(["compile", str(p), "-o", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert f"{p}:{line_of(text, 'o2: lazer')}:" in err and "unknown frame 'lazer'" in err
    assert "Traceback" not in err
    assert not (tmp_path / "out" / "laser_tracing").exists()
