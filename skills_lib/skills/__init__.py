"""The ``skills`` package: seed skills here, learned skills appended to ``__path__``."""
