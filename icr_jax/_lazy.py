"""Lazy exports for a package: names load from their modules on first access (PEP 562), so
that importing a package imports none of its modules (and a lower layer may import one of a
package's private modules without loading the layers above it)."""
import importlib


def lazy_exports(package: str, exports: dict):
    """(``__getattr__``, ``__dir__``, ``__all__``) for ``package`` whose public names are
    ``exports``: {module path relative to the package: (names, ...)}."""
    home = {name: module for module, names in exports.items() for name in names}

    def __getattr__(name):
        if name in home:
            return getattr(importlib.import_module(f"{package}.{home[name]}"), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__():
        return sorted(home)

    return __getattr__, __dir__, list(home)
