"""Device interfaces (typing.Protocol), real adapters, and ``devices.sim`` (the digital twin).

Knows no behaviours and no executive (see DESIGN.md, "Layering").
"""
