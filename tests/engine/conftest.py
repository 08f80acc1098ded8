import pytest
from meshmark.flow.plugins import load_plugins

from tests.engine import toy


@pytest.fixture
def toys():
    toy.Collect.instances.clear()
    return load_plugins(builtins=False, entry_points=False, extra={"toy": toy.plugin})
