"""Sub-commands of the ``qpik`` CLI (see qpik/cli.py), and the arguments they share."""

from __future__ import annotations

import argparse


def add_scene_argument(p: argparse.ArgumentParser) -> None:
    """``--scene``: ``default`` (the mounting plane z = 0, the default), ``none``, or a scene TOML."""
    p.add_argument("--scene", default="default", metavar="SCENE",
                   help="obstacles kept clear of and checked: 'default' (the mounting plane z = 0; the default), "
                        "'none', or a scene file (e.g. configs/scenes/table.toml)")


def load_scene(value: str):
    """The :class:`qpik.Scene` of a ``--scene`` value (None for ``none``)."""
    from qpik.scene import Scene

    if value == "none":
        return None
    return Scene.default() if value == "default" else Scene.load(value)
