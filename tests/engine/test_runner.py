"""The streaming executor on toy stages: order, fan-out, fan-in by lineage, sweeps, failures."""

from __future__ import annotations

import tracemalloc

import pytest
from meshmark.flow.config import load_pipeline
from meshmark.flow.runner import LocalExecutor, RunSettings, merge_keys

from tests.engine import toy


def run(toys, text, **settings):
    graph = load_pipeline("t.yaml", toys.registry, text=text)
    return graph, LocalExecutor().run(graph, toys.registry, RunSettings(**settings))


def sink_seen():
    return dict(toy.Collect.instances[-1].seen)


def test_linear_chain_in_order(toys):
    graph, result = run(toys, """
nodes:
  src: {stage: toy.numbers, params: {count: 3}}
  a: {stage: toy.add, inputs: {x: src}, params: {amount: 10}}
  b: {stage: toy.add, impl: twice, inputs: {x: a}, params: {amount: 1}}
  out: {stage: toy.collect, inputs: {value: b}}
""")
    assert graph.order == ["src", "a", "b", "out"]
    assert result.exit_code == 0 and result.ok
    assert sink_seen() == {"n0": 12.0, "n1": 13.0, "n2": 14.0}
    assert result.sink_summaries == {"out": {"count": 3}}
    assert result.stats["a"].ok == 3


def test_fan_out_and_generator_keys(toys):
    _, result = run(toys, """
nodes:
  src: {stage: toy.numbers, params: {count: 2}}
  fan: {stage: toy.fan, inputs: {x: src}, params: {copies: 3}}
  out: {stage: toy.collect, inputs: {value: fan}}
""")
    assert sink_seen() == {f"n{i}/copy={c}": i * 10 + c for i in range(2) for c in range(3)}
    assert result.stats["fan"].ok == 2


def test_fan_in_pairs_by_lineage(toys):
    _, result = run(toys, """
nodes:
  src: {stage: toy.numbers, params: {count: 3}}
  plus: {stage: toy.add, inputs: {x: src}, sweep: {amount: [100, 200]}, tag: attack=plus}
  pair: {stage: toy.pair, inputs: {a: plus, b: src}}
  out: {stage: toy.collect, inputs: {value: pair}}
""")
    seen = sink_seen()
    assert len(seen) == 6
    for key, (attacked, reference) in seen.items():
        # each attacked value meets the reference it came from, never another item's
        assert key.startswith(f"n{reference}/attack=plus/amount=")
        assert attacked - reference in (100, 200)


def test_union_input_and_attribute_selection(toys):
    _, result = run(toys, """
nodes:
  src: {stage: toy.numbers, params: {count: 1}}
  a: {stage: toy.add, inputs: {x: src}, tag: op=a}
  p: {stage: toy.pair, inputs: {a: src, b: a}}
  real: {stage: toy.add, inputs: {x: [src, a]}, params: {amount: 0}}
  out: {stage: toy.collect, inputs: {value: real}}
""")
    assert sink_seen() == {"n0": 0.0, "n0/op=a": 1.0}


def test_sweep_expands_when_graph_is_built(toys):
    graph = load_pipeline("t.yaml", toys.registry, text="""
params: {strengths: [1, 2, 3]}
nodes:
  src: {stage: toy.numbers}
  s: {stage: toy.add, inputs: {x: src}, sweep: {amount: "${strengths}"}}
  out: {stage: toy.collect, inputs: {value: s}}
""")
    assert [n for n in graph.order if n.startswith("s[")] == ["s[amount=1.0]", "s[amount=2.0]", "s[amount=3.0]"]
    assert graph.nodes["out"].inputs["value"][2].node == "s[amount=3.0]"
    assert graph.nodes["s[amount=2.0]"].params == {"amount": 2.0}


def test_failure_is_isolated_and_marks_dependants(toys):
    _, result = run(toys, """
nodes:
  src: {stage: toy.numbers, params: {count: 3}}
  f: {stage: toy.fail, inputs: {x: src}, params: {when: 1}}
  g: {stage: toy.add, inputs: {x: f}}
  other: {stage: toy.add, inputs: {x: src}}
  out: {stage: toy.collect, inputs: {value: g}}
""")
    assert result.exit_code == 1
    assert result.stats["f"].failed == 1 and result.stats["f"].ok == 2
    assert result.stats["g"].upstream_failed == 1 and result.stats["g"].ok == 2
    assert result.stats["other"].ok == 3
    assert result.stats["out"].upstream_failed == 1
    assert sink_seen() == {"n0": 1, "n2": 3}
    (failure,) = [f for f in result.failures if not f.upstream]
    assert failure.node == "f" and failure.key == "n1"
    assert "refusing 1" in failure.error and "toy.fail:default" in failure.error and "n1" in failure.error
    assert "ValueError" in failure.detail  # traceback kept
    assert [i["status"] for i in result.items] == ["ok", "failed", "ok"]


def test_constant_node_is_computed_once_and_broadcast(toys):
    _, result = run(toys, """
nodes:
  src: {stage: toy.numbers, params: {count: 4}}
  k: {stage: toy.constant, params: {value: 5}}
  p: {stage: toy.pair, inputs: {a: src, b: k}}
  out: {stage: toy.collect, inputs: {value: p}}
""")
    assert result.stats["k"].ok == 1
    assert sink_seen() == {f"n{i}": (i, 5) for i in range(4)}


def test_collect_keeps_outputs(toys):
    graph = load_pipeline("t.yaml", toys.registry, text="""
nodes:
  src: {stage: toy.numbers, params: {count: 2}}
  a: {stage: toy.add, inputs: {x: src}}
""")
    result = LocalExecutor().run(graph, toys.registry, RunSettings(collect=frozenset({"a"})))
    assert result.outputs == {"a": {"n0": 1.0, "n1": 2.0}}


def test_merge_keys():
    assert merge_keys(("b",), ("b", "attack=x")) == ("b", "attack=x")
    assert merge_keys(("b", "attack=x"), ("b", "attack=y")) is None
    assert merge_keys(("a",), ("b",)) is None
    assert merge_keys((), ("b", "k=1")) == ("b", "k=1")
    assert merge_keys(("b", "x=1"), ("b", "y=2")) == ("b", "x=1", "y=2")


@pytest.mark.parametrize("count", [5000])
def test_streaming_memory_is_bounded(toys, count):
    """Thousands of items flow through without the executor holding them all."""
    import numpy as np
    from meshmark.flow import Emit, hookimpl, stage
    from meshmark.flow.plugins import load_plugins

    @stage("big.source", "default", source=True)
    def big(*, count: int = 10):
        for i in range(count):
            yield Emit(np.full(20_000, i, dtype=np.float64), key=f"i{i}")  # 160 kB each

    @stage("big.double", "default")
    def double(x):
        return x * 2

    class P:
        @hookimpl
        def meshmark_register_stages(self, registry):
            registry.add(big)
            registry.add(double)

    ps = load_plugins(builtins=False, entry_points=False, extra={"big": P(), "toy": toy.plugin})
    graph = load_pipeline("t.yaml", ps.registry, text=f"""
nodes:
  src: {{stage: big.source, params: {{count: {count}}}}}
  d: {{stage: big.double, inputs: {{x: src}}}}
""")
    tracemalloc.start()
    result = LocalExecutor().run(graph, ps.registry, RunSettings())
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert result.ok and result.stats["d"].ok == count
    # all items together would be 800 MB; a handful in flight is a few MB
    assert peak < 20 * 2**20, f"peak {peak / 2**20:.1f} MiB"


def test_tag_template_names_swept_values(toys):
    graph, result = run(toys, """
nodes:
  src: {stage: toy.numbers, params: {count: 1}}
  m: {stage: toy.mode, inputs: {x: src}, sweep: {how: [up, down]}, tag: "attack={how}"}
  out: {stage: toy.collect, inputs: {value: m}}
""")
    assert [graph.nodes[n].segments for n in graph.order if n.startswith("m[")] == [("attack=up",), ("attack=down",)]
    assert set(sink_seen()) == {"n0/attack=up", "n0/attack=down"}


def test_progress_reports_items_and_nodes(toys):
    import io

    from meshmark.flow.progress import LineProgress

    graph = load_pipeline("t.yaml", toys.registry, text="""
nodes:
  src: {stage: toy.numbers, params: {count: 2}}
  a: {stage: toy.add, inputs: {x: src}}
""")
    stream = io.StringIO()
    result = LocalExecutor().run(graph, toys.registry, RunSettings(), progress=LineProgress(stream, min_interval=0))
    text = stream.getvalue()
    assert result.ok and "now: n0 · a" in text and "now: n1" in text and "2 items" in text
