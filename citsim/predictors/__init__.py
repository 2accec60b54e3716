"""Predictors behind one interface (``base.Predictor``); ``load_predictor(name)`` builds any of them.

The neural ones import torch, so they load lazily: importing
``citsim.predictors.base`` stays light.
"""

from __future__ import annotations


def load_predictor(name: str, checkpoint=None):
    """A ready predictor by name (cv, cit, cit_v1..cit_v5, pip, cslstm); see ``registry.load_predictor``."""
    from citsim.predictors.registry import load_predictor as load

    return load(name, checkpoint)
