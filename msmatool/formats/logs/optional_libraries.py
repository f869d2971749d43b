"""The optional libraries of the lab's other file formats (HDF5, TDMS, Parquet, Excel): each
imported when a file needs it, its absence one error that names the extra to install."""

from __future__ import annotations

import importlib

from msmatool.errors import DataError

#: the pip command that installs every optional format library
INSTALL_HINT = "pip install 'msmatool[formats]'"


def optional_library(module: str, package: str, what: str, label: str):
    """``module`` imported, or a DataError saying that reading (or writing) ``what`` needs
    ``package``, installed by :data:`INSTALL_HINT`."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise DataError(f"{label}: {what} needs {package}, which is not installed "
                        f"({INSTALL_HINT})") from None
