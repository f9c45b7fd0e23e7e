"""forcefit's package namespace: the public API re-exported, loaded on first use."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

import forcefit


@pytest.mark.parametrize("name", forcefit.__all__)
def test_every_public_name_is_its_modules_object(name):
    module = importlib.import_module(forcefit._EXPORTS[name])
    assert getattr(forcefit, name) is getattr(module, name)
    assert name in module.__all__


def test_submodules_are_attributes_and_unknown_names_raise():
    assert forcefit.terms.ForceTerm is forcefit.ForceTerm
    assert "ForceModel" in dir(forcefit) and "nonlinear" in dir(forcefit)
    with pytest.raises(AttributeError, match="module 'forcefit' has no attribute 'Forcemodel'"):
        forcefit.Forcemodel  # noqa: B018


def test_importing_forcefit_or_its_terms_loads_no_solver():
    code = (
        "import sys, forcefit, forcefit.terms; "
        "print(sorted(m for m in ('cvxpy', 'casadi', 'clarabel') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
