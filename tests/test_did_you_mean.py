""""Did you mean": whole names by an edit distance, over every field of the schema, through the loader's messages.

Each field name of every section of the scenario schema is mistyped four
ways (a deletion, an insertion, a swap of two adjacent characters, a change
of case) and the suggestion must name it: first through
:func:`micbench.errors.closest_names` (the one implementation every "did
you mean" uses), then through the loader, as a key of a real scenario file.
"""

from __future__ import annotations

import copy
import dataclasses
import re

import pytest
import yaml

from micbench.errors import ScenarioError, closest_names, did_you_mean
from micbench.scenario import schema
from micbench.scenario.loading import load_scenario, scenario_from_dict
from micbench.scenario.shipped import library_scenarios

pytestmark = pytest.mark.unit


def _yaml_fields(cls):
    """The names a YAML mapping of ``cls`` may hold (fields without a parser are the loader's own)."""
    return [f.name for f in dataclasses.fields(cls) if "parse" in f.metadata]


def _sections():
    """Every dataclass of the schema whose fields are YAML keys."""
    found = [obj for obj in vars(schema).values()
             if isinstance(obj, type) and dataclasses.is_dataclass(obj) and obj.__module__ == schema.__name__ and _yaml_fields(obj)]
    assert schema.Scenario in found and schema.ImpedanceSpec in found and len(found) >= 15, found
    return sorted(found, key=lambda c: c.__name__)


def typos(name):
    """``{kind: typo}``: one deletion, one insertion, one adjacent swap and one change of case of ``name``, where each
    is possible (a one-letter name has no deletion; a name of one repeated letter no swap)."""
    mid = len(name) // 2
    out = {"insertion": name[:mid] + "q" + name[mid:]}
    if len(name) > 1:
        out["deletion"] = name[:mid] + name[mid + 1:]
    pairs = [i for i in range(len(name) - 1) if name[i] != name[i + 1]]
    if pairs:
        i = min(pairs, key=lambda k: abs(k - (mid - 1)))  # (the pair nearest the middle)
        out["swap"] = name[:i] + name[i + 1] + name[i] + name[i + 2:]
    cased = [i for i, c in enumerate(name) if c.swapcase() != c]
    if cased:
        i = cased[0]
        out["case"] = name[:i] + name[i].swapcase() + name[i + 1:]
    return out


CASES = [(cls, field, kind, typo) for cls in _sections() for field in _yaml_fields(cls)
         for kind, typo in typos(field).items() if typo not in _yaml_fields(cls)]


def test_the_typos_are_what_they_say():
    assert typos("stiffness") == {"insertion": "stifqfness", "deletion": "stifness", "swap": "stfifness", "case": "Stiffness"}
    assert typos("K_p") == {"insertion": "Kq_p", "deletion": "Kp", "swap": "_Kp", "case": "k_p"}
    assert "deletion" not in typos("x") and "swap" not in typos("aa")
    assert len(CASES) > 400  # (every field of every section, about four typos each)


@pytest.mark.parametrize("cls, field, kind, typo", CASES, ids=lambda v: v.__name__ if isinstance(v, type) else str(v))
def test_every_field_name_mistyped_is_suggested(cls, field, kind, typo):
    close = closest_names(typo, _yaml_fields(cls))
    assert field in close, f"{cls.__name__}: {kind} {typo!r} -> {close}, not {field!r}"
    assert len(close) <= 2, close  # (one, or two equally close: named both; never a list of guesses)


@pytest.mark.parametrize("typo, known, expected", [
    ("stifness", ["stiffness", "damping", "normal", "position"], ["stiffness"]),
    ("Kp", ["M_d", "K_d", "K_p", "orientation"], ["K_p"]),
    ("kd", ["M_d", "K_d", "K_p", "orientation"], ["K_d"]),
    ("MD", ["M_d", "K_d", "K_p", "orientation"], ["M_d"]),
    ("mas", ["mass", "inertia", "grasp_points", "initial"], ["mass"]),
    ("mik", ["ic", "oic", "mic"], ["mic"]),
])
def test_the_issues_cases(typo, known, expected):
    assert closest_names(typo, known) == expected
    assert did_you_mean(typo, known) == f" (did you mean {expected[0]!r}?)"


def test_equally_close_names_are_both_named_and_a_stranger_gets_none():
    assert closest_names("K_x", ["K_d", "K_p"]) == ["K_d", "K_p"]
    assert did_you_mean("K_x", ["K_d", "K_p"]) == " (did you mean 'K_d' or 'K_p'?)"
    assert closest_names("trajectory", ["mass", "inertia"]) == []
    assert did_you_mean("zzz", ["mass"]) == ""
    assert closest_names("x" * 10_000, ["x" * 10_000]) == []  # (a hostile key is not compared)


# --------------------------------------------------------------------------
# through the loader: a typo as a key of a real scenario
# --------------------------------------------------------------------------
def _nested_classes(parser):
    """The schema dataclasses a field's parser builds (``nested(cls)``, ``list_of(cls)``, ``optional(nested(cls))``)."""
    found, todo, seen = [], [parser], set()
    while todo:
        fn = todo.pop()
        if id(fn) in seen:
            continue
        seen.add(id(fn))
        for cell in getattr(fn, "__closure__", None) or ():
            value = cell.cell_contents
            if isinstance(value, type) and dataclasses.is_dataclass(value):
                found.append(value)
            elif callable(value) and getattr(value, "__closure__", None):
                todo.append(value)
    return found


def _mappings(cls, data, path=()):
    """``(cls, path)`` of every mapping in ``data`` that builds a ``cls`` section, ``data`` itself first."""
    yield cls, path
    fields = {f.name: f for f in dataclasses.fields(cls) if "parse" in f.metadata}
    for key, value in data.items():
        if key not in fields:
            continue
        for inner in _nested_classes(fields[key].metadata["parse"]):
            if isinstance(value, dict):
                yield from _mappings(inner, value, path + (key,))
            elif isinstance(value, list):
                for i, item in enumerate(value):
                    if isinstance(item, dict):
                        yield from _mappings(inner, item, path + (key, i))


def _where_each_section_is():
    """``{cls: (scenario data, path of a mapping of cls)}`` for every section some shipped scenario holds."""
    where = {}
    for path in library_scenarios().values():
        data = yaml.safe_load(path.read_text())
        for cls, at in _mappings(schema.Scenario, data):
            where.setdefault(cls, (path, data, at))
    return where


WHERE = _where_each_section_is()


def test_the_shipped_scenarios_hold_most_sections():
    missing = [c.__name__ for c in _sections() if c not in WHERE]
    assert len(missing) <= 3, missing  # (the loader route below covers every section some scenario holds)


@pytest.mark.parametrize("cls", [c for c in _sections() if c in WHERE], ids=lambda c: c.__name__)
def test_the_loader_suggests_the_field_for_every_typo_of_a_section(cls):
    path, data, at = WHERE[cls]
    for field in _yaml_fields(cls):
        for kind, typo in typos(field).items():
            if typo in _yaml_fields(cls):
                continue
            mistyped = copy.deepcopy(data)
            node = mistyped
            for step in at:
                node = node[step]
            node[typo] = node.pop(field, 1)
            with pytest.raises(ScenarioError) as info:
                scenario_from_dict(mistyped, source=str(path), root=path.parent)
            message = str(info.value)
            dotted = ".".join(str(s) for s in at + (typo,))
            assert f"{dotted}: unknown key" in message, message
            hint = re.search(r"\(did you mean (.*?)\?\)", message)
            assert hint and repr(field) in hint.group(1).split(" or "), f"{kind} {typo!r}: {message}"


def _with_key(tmp_path, text, section, old, new):
    """The shipped impact.yaml with ``section``'s key ``old`` written ``new``, as a file."""
    data = yaml.safe_load(text)
    node = data
    for step in section:
        node = node[step]
    node[new] = node.pop(old)
    path = tmp_path / "typo.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.mark.parametrize("section, old, new", [(("walls", 0), "stiffness", "stifness"), (("impedance",), "K_p", "Kp"),
                                               (("object",), "mass", "Mass"), (("simulation",), "duration", "duraiton")])
def test_a_yaml_file_with_the_issues_typos_names_the_line_and_the_field(tmp_path, section, old, new):
    text = library_scenarios()["impact"].read_text()
    path = _with_key(tmp_path, text, section, old, new)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    dotted = ".".join(str(s) for s in section + (new,))
    assert re.search(rf"typo\.yaml: line \d+: {re.escape(dotted)}: unknown key \(did you mean {old!r}\?\)", message), message
    assert "\n" not in message


def test_an_override_with_a_typo_is_suggested_too():
    with pytest.raises(ScenarioError, match=r"impedance\.Kp: unknown key \(did you mean 'K_p'\?\)"):
        load_scenario("impact", ["impedance.Kp=[1, 1, 1]"])
    with pytest.raises(ScenarioError, match=r"did you mean 'stiffness'\?"):
        load_scenario("impact", ["walls.0.stifness=1e5"])


def test_a_mistyped_controller_gain_is_suggested():
    # the gains of a controller's own section (controllers.mic: W, F_int, ...) are parsed by the controller layer's
    # parse_gains, not the schema: the same "did you mean" serves them
    from micbench.sim.loop import simulate

    scn = load_scenario("impact", ["controllers.mic.f_int=[0.0, 0.0, 0.0, 0.0]", "simulation.duration=0.01"])
    with pytest.raises(ScenarioError, match=r"controllers\.mic\.f_int: unknown gain \(did you mean 'F_int'\?\)"):
        simulate(scn, "mic")
