"""The top-level package exposes exactly what ``cdsp.__all__`` lists."""

import importlib.metadata
import types

import cdsp


def test_every_name_in_all_is_importable():
    """Every name listed in ``cdsp.__all__`` can be imported from cdsp."""
    namespace: dict = {}
    exec("from cdsp import *", namespace)
    for name in cdsp.__all__:
        assert name in namespace, name
        assert getattr(cdsp, name) is namespace[name]


def test_all_lists_every_public_name():
    """Every public non-module attribute of cdsp is listed in ``cdsp.__all__``."""
    for name in cdsp.__all__:  # the exports are imported on first use (cdsp.__getattr__)
        getattr(cdsp, name)
    public = {
        name
        for name, value in vars(cdsp).items()
        if not name.startswith("_") and not isinstance(value, types.ModuleType)
    }
    assert public == set(cdsp.__all__)


def test_all_has_no_duplicates():
    """``cdsp.__all__`` names each export once."""
    assert len(cdsp.__all__) == len(set(cdsp.__all__))


def test_version_is_the_installed_distribution_version():
    """``cdsp.__version__`` comes from the installed package metadata."""
    assert cdsp.__version__ == importlib.metadata.version("cdsp")
