"""aircatch: collaborative capture of an aerial object by several UAVs.

The layers (see DESIGN.md): ``world`` (MuJoCo simulation), ``sensors``, ``perception``,
``guidance``, ``mission``, ``vehicle`` and ``experiments``.  Only ``world`` imports MuJoCo.
"""

__version__ = "0.1.0"
