"""The session record leaving the product: exports the gait lab opens (C3D, OpenSim ``.mot``, the CSV).

A layer above ``runtime`` (it reads recordings) beside ``presets``; nothing below imports it.
"""
