"""Groot2 / BehaviorTree.CPP v4 interop: tree files to BT.CPP XML with a TreeNodesModel generated
from the node registry (``export``), and that XML back to a tree file (``importer``).

``values`` encodes parameter values as BT.CPP port strings and back, ``model`` says how each node
type appears in BT.CPP (its element and ports), ``xml_read`` reads XML with line numbers.
"""
