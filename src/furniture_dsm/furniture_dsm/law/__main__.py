"""``python -m furniture_dsm.law``: compile every control-law kernel into its cache (see law.jit)."""

from .jit import warm

warm()
