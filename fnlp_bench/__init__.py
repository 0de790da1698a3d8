"""fnlp-bench: learning the feasibility of factored nonlinear programs in manipulation planning."""

from __future__ import annotations

__version__ = "0.1.0"
