"""Where an installed package's shared files are: `share/<pkg>` as the ament index lays it out.

A sourced ROS 2 install names its prefixes in AMENT_PREFIX_PATH; the PyPI wheels and a
non-editable install put share/ under the interpreter's prefix (the venv). An editable install
(`pip install -e`, like colcon's --symlink-install) installs no data files: its package folder in
the source tree has the same layout as share/<pkg> (package.xml, launch/, config/), so that
folder is the share.
"""
from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path


class PackageNotFound(LookupError):
    """No share folder for the package: it is not installed."""


def package_share(pkg: str) -> Path:
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes += [sys.prefix, sys.base_prefix]
    for prefix in prefixes:
        d = Path(prefix) / "share" / pkg
        if d.is_dir():
            return d
    try:
        spec = importlib.util.find_spec(pkg)
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.origin:
        source = Path(spec.origin).resolve().parent.parent
        if (source / "package.xml").exists():
            return source
    raise PackageNotFound(f"package '{pkg}' is not installed (no share/{pkg} under "
                          f"{', '.join(prefixes)})")
