"""Policy tests share the top-level fixtures (tests/conftest.py)."""
