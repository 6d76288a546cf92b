"""What the torch-side tests share: loading an example script of python/examples as a module."""

import importlib.util

import astrodog


def load_example(name: str):
    """python/examples/NAME.py, imported (its main() not run)."""
    path = astrodog.source_root() / f"python/examples/{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
