"""Cell builders shared by the notebook generators (make_*.py write the .ipynb files)."""
from __future__ import annotations

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

KERNEL = {"kernelspec": {"display_name": "Python 3", "language": "python", "name": "python3"},
          "language_info": {"name": "python"}}


def md(text):
    return new_markdown_cell(text.strip("\n"))


def code(text):
    return new_code_cell(text.strip("\n"))


def write(cells, path) -> None:
    """Write ``cells`` as a notebook without outputs to ``path``."""
    nbformat.write(new_notebook(cells=cells, metadata=KERNEL), path)
    print("wrote", path)
