"""The examples in the profiles docstrings run and hold."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import cfstream.profiles

MODULES = sorted(info.name for info in
                 pkgutil.iter_modules(cfstream.profiles.__path__, "cfstream.profiles."))


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0


def test_the_examples_are_found():
    attempted = sum(doctest.testmod(importlib.import_module(name)).attempted for name in MODULES)
    assert attempted >= 15
