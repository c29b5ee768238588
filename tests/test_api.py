"""Meta-tests of the public API: documented, and strict about unknown options."""

import importlib
import inspect

import pytest
from numpydoc import docscrape
from numpydoc.validate import validate

from conftest import public_modules


def _public_callables():
    for modname in public_modules():
        mod = importlib.import_module(modname)
        for name, obj in vars(mod).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
                continue
            if inspect.isfunction(obj):
                yield f"{modname}.{name}", obj
            elif inspect.isclass(obj):
                for k, v in vars(obj).items():
                    if inspect.isfunction(v) and not k.startswith("_"):
                        yield f"{modname}.{name}.{k}", v


PUBLIC = sorted(_public_callables(), key=lambda kv: kv[0])


def _public_classes():
    for modname in public_modules():
        mod = importlib.import_module(modname)
        for name, obj in vars(mod).items():
            if not name.startswith("_") and inspect.isclass(obj) and obj.__module__ == mod.__name__:
                yield f"{modname}.{name}"


CLASSES = sorted(_public_classes())


def test_there_is_a_public_api():
    assert len(PUBLIC) > 100


@pytest.mark.parametrize("name,func", PUBLIC, ids=[n for n, _ in PUBLIC])
def test_public_callable_is_documented(name, func):
    doc = inspect.getdoc(func)
    assert doc, f"{name} has no docstring"
    if "Parameters" in doc:
        params = [p for p in inspect.signature(func).parameters
                  if p not in ("self", "cls") and not p.startswith("_")]
        missing = [p for p in params if p not in doc]
        assert not missing, f"{name}: parameters {missing} are not documented"


_CHECKS = {"GL08", "PR01", "PR02", "RT01", "YD01"}


@pytest.mark.parametrize("name", [n for n, _ in PUBLIC] + CLASSES)
def test_public_callable_passes_numpydoc_validation(name):
    """Every parameter documented, none invented, a Returns (or Yields) section where a value comes back;
    the same checks the API reference build runs (docs/conf.py), here with the object's name."""
    errors = [f"{code} {msg}" for code, msg in validate(name)["errors"] if code in _CHECKS]
    assert not errors, f"{name}: " + "; ".join(errors)


def _resolve(name):
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for part in parts[i:]:
            obj = getattr(obj, part)
        return obj
    raise LookupError(name)


@pytest.mark.parametrize("name", [n for n, _ in PUBLIC] + CLASSES)
def test_numeric_entries_carry_their_unit(name):
    """Every float or array parameter, return and yield states its unit in brackets ([rad], [s],
    [-] for dimensionless values): the code works in SI and radians, and a reader must not guess."""
    obj = _resolve(name)
    doc = docscrape.ClassDoc(obj) if inspect.isclass(obj) else docscrape.FunctionDoc(obj)
    missing = [f"{section} {entry.name or '(unnamed)'}: {entry.type}"
               for section in ("Parameters", "Returns", "Yields") for entry in doc[section]
               if any(k in entry.type for k in ("float", "ndarray", "array"))
               and "[" not in entry.type + " ".join(entry.desc)]
    assert not missing, f"{name}: no [unit] for " + "; ".join(missing)


def test_unknown_simulation_options_are_rejected(paper_problem):
    from schedopt.problem import reference_schedule
    from schedopt.sim import simulate
    from schedopt.spec import SpecError
    with pytest.raises((SpecError, TypeError)):
        simulate(paper_problem, reference_schedule(paper_problem), runs=2, bogus_option=1)


def test_unknown_design_keywords_are_rejected(paper_problem):
    from schedopt.design import design
    with pytest.raises(TypeError):
        design(paper_problem, bogus_option=1)
