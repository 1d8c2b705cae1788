"""Every node's blackboard access is exactly the ports it declares (what `screwdrive nodes` shows)."""

from __future__ import annotations

import pytest

from screwdrive.executive.run.session import compile_only


@pytest.mark.parametrize("variant", ["assembly_object_1", "assembly_object_2"])
def test_blackboard_access_matches_declared_ports(variant):
    _, tree = compile_only(variant)
    checked = 0
    for node in tree.root.iterate():
        spec = getattr(type(node), "NODE_SPEC", None)
        client = getattr(node, "bb", None)
        if spec is None or client is None:
            continue
        assert set(client.write) == set(spec.writes), node.name
        assert set(client.read) == set(spec.reads) - set(spec.writes), node.name
        checked += 1
    assert checked >= 12
