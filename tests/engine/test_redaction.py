"""Secrets are redacted by place and by whole token, never by substring (issue 15, items 3 and 11)."""

from __future__ import annotations

import json

import pytest
from meshmark.flow.config import load_pipeline, parse_overrides
from meshmark.flow.errors import ConfigError
from meshmark.flow.execute import run_pipeline
from meshmark.flow.redact import is_secret_name, redact_argv, redact_text

PIPELINE = """pipeline: embed
params:
  key: demo
  count: 2
secrets: [key]
nodes:
  src: {stage: toy.numbers, params: {count: "${count}"}}
  out: {stage: toy.collect, inputs: {value: src}, params: {label: "${key}"}}
"""


def _run(toys, tmp_path, text, key, *, name="embed.yaml"):
    p = tmp_path / name
    p.write_text(text)
    argv = ["run", str(p), "--set", f"key={key}", "--executor", "local"]
    result, run_dir = run_pipeline(p, overrides=parse_overrides([f"key={key}"]), out=tmp_path / "run",
                                   plugins=toys, argv=argv)
    assert result.ok, [f.error for f in result.failures]
    return {n: (run_dir / n).read_text() for n in ("manifest.json", "pipeline.yaml", "items.jsonl")}


def test_a_key_equal_to_another_field_leaves_that_field_alone(toys, tmp_path):
    files = _run(toys, tmp_path, PIPELINE, "local")
    manifest = json.loads(files["manifest.json"])
    assert manifest["executor"] == "local"
    assert manifest["params"] == {"key": "***", "count": 2}
    assert manifest["argv"][2:] == ["--set", "key=***", "--executor", "local"]
    assert "label: '***'" in files["pipeline.yaml"] and "key: '***'" in files["pipeline.yaml"]
    assert "local" not in files["pipeline.yaml"].replace(str(tmp_path), "")


def test_a_one_letter_key_does_not_cut_words(toys, tmp_path):
    files = _run(toys, tmp_path, PIPELINE, "e")
    manifest = json.loads(files["manifest.json"])
    assert manifest["pipeline"] == "embed" and "***mb***d" not in "".join(files.values())
    assert manifest["params"]["key"] == "***" and manifest["status"] == "ok"


def test_free_text_is_redacted_by_whole_token():
    assert redact_text("embed with key e: e is wrong", ["e"]) == "embed with key ***: *** is wrong"
    assert redact_text("the local executor; got 'local'", ["local"]) == "the *** executor; got '***'"
    assert redact_text("localhost, mylocal, local_x", ["local"]) == "localhost, mylocal, local_x"
    assert redact_text("key -k- and x-k-y", ["-k-"]) == "key *** and x***y"  # no word edge to respect
    key = "back\\slash\ttab"
    assert redact_text(f"got {key!r}", [key]) == "got '***'"  # as it shows inside a repr


def test_argv_is_redacted_by_place():
    argv = ["embed", "local", "--key", "local", "--key=local", "--set", "key=local", "--set", "record_key=local",
            "--set", "models=local", "--executor", "local"]
    assert redact_argv(argv, ["key"]) == ["embed", "local", "--key", "***", "--key=***", "--set", "key=***",
                                          "--set", "record_key=***", "--set", "models=local", "--executor", "local"]


@pytest.mark.parametrize("name,secret", [("key", True), ("record_key", True), ("KEY", True), ("password", True),
                                         ("keys", False), ("monkey", False), ("key_size", False), ("models", False)])
def test_secret_names(name, secret):
    assert is_secret_name(name) is secret


def test_key_params_are_secret_even_when_secrets_forgets_them(toys, tmp_path):
    text = PIPELINE.replace("secrets: [key]\n", "").replace("key: demo", "api_key: s3cr3t-value").replace(
        "${key}", "${api_key}")
    graph = load_pipeline("p.yaml", toys.registry, text=text)
    assert graph.secrets == ("api_key",)
    assert graph.to_dict()["params"]["api_key"] == "***"
    assert graph.to_dict()["nodes"][1]["params"]["label"] == "***"
    assert "s3cr3t-value" not in graph.render()
    p = tmp_path / "p.yaml"
    p.write_text(text)
    result, run_dir = run_pipeline(p, out=tmp_path / "run", plugins=toys, argv=["--set", "api_key=s3cr3t-value"])
    assert result.ok
    for f in ("manifest.json", "pipeline.yaml", "items.jsonl"):
        assert "s3cr3t-value" not in (run_dir / f).read_text(), f


def test_validation_messages_redact_secret_values(toys):
    text = PIPELINE.replace('count: "${count}"', 'count: "${key}"').replace("  count: 2\n", "")
    with pytest.raises(ConfigError) as info:
        load_pipeline("p.yaml", toys.registry, text=text, overrides={"key": "hunter2"})
    assert "hunter2" not in str(info.value) and "got '***'" in str(info.value), str(info.value)
