"""Fault and input tests (issue 6): a package, so that this conftest.py does not shadow
tests/conftest.py."""
