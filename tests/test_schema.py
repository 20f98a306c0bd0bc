"""The editor schema (``itascc schema``): every spec of task_specs/ validates against it, and
each section's properties are the keys the parser allows."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from itascc.cli import main
from itascc.spec import parse
from itascc.spec.jsonschema import json_schema, plain_data, sections
from itascc.spec.yamlsrc import load_yaml

jsonschema = pytest.importorskip("jsonschema")
ROOT = Path(__file__).resolve().parents[1]
# the specs (not their NAME.scenarios.yaml, NAME.sweeps.yaml companions)
SPECS = sorted(p for p in (ROOT / "task_specs").glob("*.yaml") if "." not in p.stem)


def _validator():
    cls = jsonschema.Draft202012Validator
    schema = json_schema()
    cls.check_schema(schema)
    return cls(schema)


@pytest.mark.parametrize("spec", SPECS, ids=lambda p: p.stem)
def test_task_specs_validate(spec):
    errors = list(_validator().iter_errors(plain_data(load_yaml(spec))))
    assert not errors, "\n".join(f"{list(e.absolute_path)}: {e.message}" for e in errors)


def test_sections_name_the_parsers_keys():
    secs = sections()
    consts = sorted(n for n in dir(parse) if n.endswith("_KEYS") and n != "SUB_KEYS")
    assert sorted(secs) == consts, "a section of the parser without a schema, or the reverse"
    for name, sec in secs.items():
        assert sorted(sec["properties"]) == sorted(getattr(parse, name)), name
        assert sec["additionalProperties"] is False, name


def test_unknown_keys_rejected_by_both(tmp_path):
    """A key the parser refuses, the schema refuses too, in every section of the paper task."""
    import yaml

    data = plain_data(load_yaml(ROOT / "task_specs/contour_following.yaml"))
    v = _validator()
    places = [(), ("robots", "robot1"), ("frames", "workpiece"), ("uncertainty", "contour"),
              ("loops", "a"), ("constraints", 0), ("measurements", "z1"),
              ("robots", "robot2", "base")]
    for where in places:
        d = json.loads(json.dumps(data))
        node = d
        for k in where:
            node = node[k]
        node["bogus_key"] = 1
        assert not v.is_valid(d), where
        d["robots"]["robot1"]["urdf"] = str(ROOT / "task_specs/robots/ur5.urdf")
        d["robots"]["robot2"]["urdf"] = str(ROOT / "task_specs/robots/ur5.urdf")
        p = tmp_path / "bad.yaml"
        p.write_text(yaml.safe_dump(d, sort_keys=False))
        with pytest.raises(parse.SpecError, match="unknown key 'bogus_key'"):
            parse.parse_spec(p)


def test_cli_writes_the_schema(tmp_path, capsys):
    out = tmp_path / "s.json"
    assert main(["schema", "-o", str(out)]) == 0
    assert json.loads(out.read_text()) == json_schema()
    capsys.readouterr()
    assert main(["schema"]) == 0
    assert json.loads(capsys.readouterr().out)["$schema"].endswith("2020-12/schema")
