"""Sphinx configuration of the schedopt API reference.

Build: ``python -m sphinx -W -b html docs docs/_build/html``. The docstrings are numpydoc;
numpydoc's validation runs on every public function, method and class, and with ``-W`` a
missing Parameters entry, a documented parameter that does not exist, or a missing Returns
section fails the build (``tests/test_docs.py`` runs it in the test suite).
"""

import importlib
import pkgutil
import re

import schedopt

project = "schedopt"
release = version = schedopt.__version__
author = "schedopt contributors"
copyright = "schedopt contributors"

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
]

templates_path = ["_templates"]
exclude_patterns = ["_build", "figures"]
root_doc = "index"

autosummary_generate = True
# Each object is documented once, in the module that defines it: a package's __all__
# re-exports are not documented again.
autodoc_default_options = {"members": True, "member-order": "bysource", "ignore-module-all": True}
autodoc_typehints = "none"            # types are written in the numpydoc sections

# numpydoc renders the sections; autodoc lists the members, so numpydoc's own member
# tables would list them twice.
numpydoc_show_class_members = False
numpydoc_xref_param_type = False
numpydoc_validation_checks = {
    "GL08",   # the object has no docstring
    "PR01",   # a parameter is not documented
    "PR02",   # a documented parameter does not exist
    "RT01",   # no Returns section though the function returns a value
    "YD01",   # no Yields section in a generator
}


def _imported_names():
    """Exact patterns for the names a public module imports from elsewhere.

    autodoc documents each object in the module that defines it, but it still hands the
    docstrings of imported names (``Path``, ``dataclass``, a sibling's class) to numpydoc,
    which would validate them again under the importing module's name.
    """
    names = set()
    for info in pkgutil.walk_packages(schedopt.__path__, "schedopt."):
        if any(part.startswith("_") for part in info.name.split(".")[1:]):
            continue
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if getattr(obj, "__module__", info.name) != info.name and callable(obj):
                names.add("^" + re.escape(f"{info.name}.{name}") + "$")
    return names


numpydoc_validation_exclude = {
    r"\._[a-zA-Z]",          # private names
    r"\.__\w+__$",           # special methods
    r"^schedopt\.cli\b",      # the command line is described in the README
} | _imported_names()

html_theme = "alabaster"
html_title = f"schedopt {release}"
