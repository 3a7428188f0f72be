"""Design: bounds, errors that name the field, vector views and file round-trips."""
import json
import math

import numpy as np
import pytest

from bodies.design import (FIELDS, SYMMETRIC_KEYS, Design, DesignError, expand_key,
                           parse_assignments, read_designs_csv, write_designs_csv)
from bodies.skeleton import ACTUATED_JOINTS, JOINTS


def test_field_table_covers_every_part_of_D():
    keys = [f.key for f in FIELDS]
    assert len(keys) == len(set(keys))
    assert {k.split(".")[0] for k in keys} == {"beta", "weight", "height", "length", "size",
                                              "density", "friction", "gear"}
    d = Design.default()
    assert set(d.group("length")) == set(JOINTS) and set(d.group("size")) == set(JOINTS)
    assert set(d.group("density")) == set(JOINTS)
    assert set(d.group("gear")) == set(ACTUATED_JOINTS) == set(d.group("friction"))
    assert d.group("density")["L_Hand"] == 1000.0 and d.weight == 1.0 and d.height == 1.0
    for f in FIELDS:
        assert f.low <= f.base <= f.high


def test_out_of_range_names_field_value_and_bounds():
    with pytest.raises(DesignError, match=r"'gear\.L_Knee' = 5\.0 is outside its bounds \[0\.25, 4\]"):
        Design({"gear.L_Knee": 5.0})
    with pytest.raises(DesignError, match=r"'density\.Head' = 100\.0 .*\[700, 3000\] kg/m\^3"):
        Design({"density.Head": 100.0})


def test_unknown_and_non_numeric_fields():
    with pytest.raises(DesignError, match="unknown design field 'gear.L_Tail'"):
        Design({"gear.L_Tail": 1.0})
    with pytest.raises(DesignError, match="unknown design field 'mass'"):
        expand_key("mass")
    with pytest.raises(DesignError, match="not a number"):
        Design({"weight": "heavy"})
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(DesignError, match="'height'"):
            Design({"height": bad})


def test_bounds_are_inclusive_and_just_past_is_rejected():
    for f in FIELDS:
        assert Design({f.key: f.low})[f.key] == f.low
        assert Design({f.key: f.high})[f.key] == f.high
        step = 1e-9 * max(1.0, abs(f.high - f.low))
        with pytest.raises(DesignError, match=f.key.replace(".", r"\.")):
            Design({f.key: f.high + step})
        with pytest.raises(DesignError, match=f.key.replace(".", r"\.")):
            Design({f.key: f.low - step})


def test_group_all_and_level_tied_aliases():
    d = Design({"gear.all": 2.0})
    assert all(v == 2.0 for v in d.group("gear").values())
    d = Design({"length.L_Knee": 1.2})
    assert d.group("length")["L_Knee"] == d.group("length")["R_Knee"] == 1.2
    assert d["length.Knee"] == 1.2
    with pytest.raises(DesignError, match="name the same field 'length.Knee'"):
        Design({"length.L_Knee": 1.2, "length.R_Knee": 1.1})
    # later assignments win over a group-wide one
    d = Design.default().with_values({"gear.all": 2.0, "gear.L_Knee": 3.0})
    assert d.group("gear")["L_Knee"] == 3.0 and d.group("gear")["R_Knee"] == 2.0


def test_normalised_view_round_trip_and_endpoints():
    rng = np.random.default_rng(0)
    for _ in range(20):
        d = Design.random(rng)
        x = d.normalized()
        assert x.shape == (len(FIELDS),) and np.all(np.abs(x) <= 1.0)
        np.testing.assert_allclose(Design.from_normalized(x).array(), d.array(), rtol=0, atol=1e-12)
    assert np.allclose(Design.from_normalized(-np.ones(len(FIELDS))).array(), [f.low for f in FIELDS])
    assert np.allclose(Design.from_normalized(np.ones(len(FIELDS))).array(), [f.high for f in FIELDS])
    with pytest.raises(DesignError, match="outside its bounds"):
        Design.from_normalized(np.full(len(FIELDS), 1.5))
    assert Design.from_normalized(np.full(len(FIELDS), 1.5), clip=True) == Design.from_normalized(np.ones(len(FIELDS)))
    with pytest.raises(DesignError, match="NaN"):
        Design.from_normalized(np.full(len(FIELDS), np.nan))
    with pytest.raises(DesignError, match=f"has {len(FIELDS)} values"):
        Design.from_normalized(np.zeros(3))


def test_symmetric_view_halves_the_sided_fields():
    sided = [f.key for f in FIELDS if ".L_" in f.key]
    assert len(SYMMETRIC_KEYS) == len(FIELDS) - len(sided)
    rng = np.random.default_rng(1)
    d = Design.random(rng, symmetric=True)
    assert d.is_symmetric()
    assert d.group("gear")["L_Elbow"] == d.group("gear")["R_Elbow"]
    np.testing.assert_allclose(Design.from_normalized(d.normalized(symmetric=True), symmetric=True).array(),
                               d.array(), atol=1e-12)
    assert not Design.random(rng).is_symmetric()


def test_json_round_trip_is_exact(tmp_path):
    d = Design.random(np.random.default_rng(2))
    assert Design.from_json(d.to_json()) == d
    d.save(tmp_path / "d.json")
    assert Design.load(tmp_path / "d.json") == d
    data = json.loads(d.to_json())
    assert data["gear"]["L_Knee"] == d.group("gear")["L_Knee"] and "Knee" in data["length"]


def test_json_errors_name_the_file(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text("{not json")
    with pytest.raises(DesignError, match="bad.json: not valid JSON"):
        Design.load(p)
    p.write_text(json.dumps({"gear": {"L_Knee": 9}}))
    with pytest.raises(DesignError, match=r"bad.json: design field 'gear.L_Knee' = 9"):
        Design.load(p)
    p.write_text("[1, 2]")
    with pytest.raises(DesignError, match="a design is a JSON object"):
        Design.load(p)
    p.write_text("")
    with pytest.raises(DesignError, match="not valid JSON"):
        Design.load(p)
    with pytest.raises(DesignError, match="cannot read"):
        Design.load(tmp_path / "missing.json")


def test_csv_round_trip_and_bad_rows_do_not_stop_the_rest(tmp_path):
    rng = np.random.default_rng(3)
    designs = [Design.random(rng) for _ in range(4)]
    write_designs_csv(tmp_path / "all.csv", designs)
    rows = list(read_designs_csv(tmp_path / "all.csv"))
    assert [r.design for r in rows] == designs
    p = tmp_path / "some.csv"
    p.write_text("name,weight,gear.all,beta.muscle,size.L_Hand\n"
                 "a,1.2,2,0.9,1.5\n"
                 "b,7,,,\n"
                 "c,,,,\n"
                 "d,1.0,x,,\n")
    rows = list(read_designs_csv(p))
    assert [r.line for r in rows] == [2, 3, 4, 5]
    assert rows[0].design["weight"] == 1.2 and rows[0].design.group("gear")["Neck"] == 2.0
    assert rows[1].design is None and "some.csv, line 3" in rows[1].error and "'weight' = 7" in rows[1].error
    assert rows[2].design == Design.default()
    assert rows[3].design is None and "line 5" in rows[3].error and "not a number" in rows[3].error


def test_csv_header_errors(tmp_path):
    p = tmp_path / "h.csv"
    p.write_text("weight,tail_length\n1,2\n")
    with pytest.raises(DesignError, match=r"unknown design column\(s\) \['tail_length'\]"):
        list(read_designs_csv(p))
    p.write_text("")
    with pytest.raises(DesignError, match="empty design CSV"):
        list(read_designs_csv(p))


def test_parse_assignments():
    assert parse_assignments(["gear.all=2", "weight=1.2"]) == {"gear.all": 2.0, "weight": 1.2}
    with pytest.raises(DesignError, match="expected KEY=VALUE"):
        parse_assignments(["weight"])
    with pytest.raises(DesignError, match="unknown design field 'wieght'"):
        parse_assignments(["wieght=1"])
