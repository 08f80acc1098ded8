"""Every validation error from a small bad YAML file: message and line number, all at once."""

from __future__ import annotations

import pytest
from meshmark.flow.config import load_pipeline, parse_overrides
from meshmark.flow.errors import ConfigError


def problems(toys, text, overrides=None):
    with pytest.raises(ConfigError) as info:
        load_pipeline("bad.yaml", toys.registry, text=text, overrides=overrides)
    return info.value.problems


def one(toys, text, **kw):
    found = problems(toys, text, **kw)
    assert len(found) == 1, [str(p) for p in found]
    return found[0]


def test_unknown_stage_did_you_mean_and_choices(toys):
    p = one(toys, """nodes:
  src: {stage: toy.numbers}
  a:
    stage: toy.ad
    inputs: {x: src}
""")
    assert p.line == 4 and p.node == "a"
    assert "unknown stage 'toy.ad'" in p.message and "did you mean 'toy.add'" in p.message
    assert "toy.numbers" in p.message  # the list of choices


def test_unknown_impl(toys):
    p = one(toys, """nodes:
  src: {stage: toy.numbers}
  a: {stage: toy.add, impl: twise, inputs: {x: src}}
""")
    assert p.line == 3 and "no impl 'twise'" in p.message and "did you mean 'twice'" in p.message
    assert "choices: default, twice" in p.message


def test_unknown_and_ill_typed_params(toys):
    found = problems(toys, """nodes:
  src: {stage: toy.numbers}
  a:
    stage: toy.add
    inputs: {x: src}
    params:
      amont: 2
  b:
    stage: toy.add
    inputs: {x: src}
    params:
      amount: "lots"
  c:
    stage: toy.mode
    inputs: {x: src}
    params: {how: sideways, scale: [1, "x"]}
""")
    msgs = {(p.line, p.node): p.message for p in found}
    assert "no param 'amont'" in msgs[(7, "a")] and "did you mean 'amount'" in msgs[(7, "a")]
    assert "must be float, got 'lots'" in msgs[(12, "b")]
    c = [p.message for p in found if p.node == "c"]
    assert any("'how'" in m and "one of 'up', 'down'" in m for m in c)
    assert any("'scale'" in m and "list[float] | null" in m for m in c)
    assert len(found) == 4


def test_missing_input_and_unknown_input_and_unknown_node(toys):
    found = problems(toys, """nodes:
  src: {stage: toy.numbers}
  a: {stage: toy.pair, inputs: {a: src}}
  b: {stage: toy.add, inputs: {y: src}}
  c: {stage: toy.add, inputs: {x: scr}}
""")
    text = "\n".join(map(str, found))
    assert "bad.yaml:3: node 'a': missing input 'b' of stage toy.pair:default" in text
    assert "bad.yaml:4: node 'b': stage toy.add:default has no input 'y'" in text
    assert "bad.yaml:4: node 'b': missing input 'x'" in text
    assert "bad.yaml:5: node 'c': input 'x' refers to unknown node 'scr' (did you mean 'src'?)" in text


def test_cycle_is_named(toys):
    p = one(toys, """nodes:
  src: {stage: toy.numbers}
  a: {stage: toy.pair, inputs: {a: src, b: c}}
  b: {stage: toy.add, inputs: {x: a}}
  c: {stage: toy.add, inputs: {x: b}}
""")
    assert "cycle:" in p.message
    cycle = p.message.split("cycle: ")[1].split(" -> ")
    assert cycle[0] == cycle[-1] and set(cycle) == {"a", "b", "c"}


def test_unused_and_misspelled_keys(toys):
    found = problems(toys, """pipeline: t
parms: {x: 1}
params:
  unused: 3
nodes:
  src: {stage: toy.numbers, inptus: {}}
""")
    text = "\n".join(map(str, found))
    assert "bad.yaml:2: unknown key 'parms' (did you mean 'params'?)" in text
    assert "bad.yaml:4: param 'unused' is not used by any node" in text
    assert "bad.yaml:6: node 'src': unknown key 'inptus' (did you mean 'inputs'?)" in text


def test_unknown_param_reference_and_set_override(toys):
    text = """params: {n: 2}
nodes:
  src: {stage: toy.numbers, params: {count: "${m}"}}
"""
    found = problems(toys, text)
    assert any("unknown pipeline param ${m}" in p.message and p.line == 3 for p in found)
    found = problems(toys, """params: {n: 2}
nodes:
  src: {stage: toy.numbers, params: {count: "${n}"}}
""", overrides={"nn": 3})
    assert "--set nn: the pipeline has no param 'nn' (did you mean 'n'?)" in found[0].message


def test_set_override_types(toys):
    g = load_pipeline("t.yaml", toys.registry, text="""params: {n: 2}
nodes:
  src: {stage: toy.numbers, params: {count: "${n}"}}
""", overrides=parse_overrides(["n=5"]))
    assert g.nodes["src"].params["count"] == 5
    assert parse_overrides(["models=[a.obj, b.obj]", "x=0.5", "s=hello"]) == {
        "models": ["a.obj", "b.obj"], "x": 0.5, "s": "hello"}
    with pytest.raises(ConfigError, match="expected name=value"):
        parse_overrides(["novalue"])


def test_python_tags_rejected(toys):
    p = one(toys, """nodes:
  src: !!python/object/apply:os.system ["echo pwned"]
""")
    assert p.line == 2 and "tags are not allowed" in p.message


def test_duplicate_keys_and_bad_yaml(toys):
    p = one(toys, """nodes:
  src: {stage: toy.numbers}
  src: {stage: toy.numbers}
""")
    assert "duplicate key 'src'" in p.message and p.line == 3
    p = one(toys, "nodes:\n  src: {stage: toy.numbers\n")
    assert "invalid YAML" in p.message


def test_missing_stage_and_nodes(toys):
    p = one(toys, "params: {}\n")
    assert "needs a 'nodes' mapping" in p.message
    p = one(toys, "nodes:\n  a: {impl: x}\n")
    assert "missing 'stage'" in p.message and p.line == 2


def test_sweep_errors(toys):
    found = problems(toys, """nodes:
  src: {stage: toy.numbers}
  a: {stage: toy.add, inputs: {x: src}, sweep: {amout: [1, 2]}}
  b: {stage: toy.add, inputs: {x: src}, sweep: {amount: 3}}
  c: {stage: toy.add, inputs: {x: src}, sweep: {amount: [1, "x"]}}
""")
    text = "\n".join(map(str, found))
    assert "bad.yaml:3: node 'a': cannot sweep 'amout'" in text
    assert "bad.yaml:4: node 'b': sweep 'amount' needs a non-empty list" in text
    assert "bad.yaml:5: node 'c': sweep 'amount' of stage toy.add:default takes float, got 'x'" in text


def test_all_errors_reported_at_once(toys):
    found = problems(toys, """nodes:
  src: {stage: toy.numbers, params: {cont: 1}}
  a: {stage: toy.nope, inputs: {x: src}}
  b: {stage: toy.add, inputs: {x: zzz}}
""")
    assert {p.line for p in found} == {2, 3, 4}


def test_two_sources_rejected(toys):
    p = one(toys, """nodes:
  a: {stage: toy.numbers}
  b: {stage: toy.numbers}
""")
    assert "one source stage" in p.message
