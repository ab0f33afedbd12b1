"""pspc: Probabilistic Safety Programs compiled to graphical models, with certified safety bounds."""

from __future__ import annotations

__version__ = "0.1.0"
