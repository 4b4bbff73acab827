"""In-tree PEP 517 build backend for the trackcal Python client (standard library only).

Why not setuptools: with setuptools < 70.1, building a wheel needs the separate ``wheel``
package, which a lab machine without network access often lacks. The package is a handful of
pure-Python files, so this backend writes the wheel (a zip with METADATA / WHEEL / RECORD,
PEP 427) and the sdist itself from the [project] table of pyproject.toml. pip uses it like any
backend, also with ``--no-build-isolation``; nothing needs to be downloaded.
"""
from __future__ import annotations

import base64
import hashlib
import io
import os
import tarfile
import zipfile
from typing import Dict, List, Optional, Tuple

try:
    import tomllib  # Python >= 3.11
except ImportError:  # pragma: no cover - older Pythons need tomli to build (not to run)
    import tomli as tomllib  # type: ignore[no-redef]

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SRC = os.path.join(ROOT, "src")
TAG = "py3-none-any"


def _project() -> dict:
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as f:
        return tomllib.load(f)["project"]


def _dist_name(p: dict) -> str:
    return p["name"].replace("-", "_")


def _metadata(p: dict) -> str:
    lines = ["Metadata-Version: 2.1", "Name: %s" % p["name"], "Version: %s" % p["version"],
             "Summary: %s" % p.get("description", "")]
    if "requires-python" in p:
        lines.append("Requires-Python: %s" % p["requires-python"])
    for dep in p.get("dependencies", []):
        lines.append("Requires-Dist: %s" % dep)
    for extra, deps in p.get("optional-dependencies", {}).items():
        lines.append("Provides-Extra: %s" % extra)
        for dep in deps:
            lines.append('Requires-Dist: %s; extra == "%s"' % (dep, extra))
    body = ""
    readme = p.get("readme")
    if readme and os.path.exists(os.path.join(ROOT, readme)):
        lines.append("Description-Content-Type: text/markdown")
        with open(os.path.join(ROOT, readme), encoding="utf-8") as f:
            body = "\n" + f.read()
    return "\n".join(lines) + "\n" + body


def _package_files() -> List[Tuple[str, str]]:
    """(archive name, file path) of everything under src/, sorted, without caches."""
    out = []
    for dirpath, dirnames, filenames in os.walk(SRC):
        dirnames[:] = sorted(d for d in dirnames if d != "__pycache__" and not d.endswith(".egg-info"))
        for fn in sorted(filenames):
            if fn.endswith((".pyc", ".pyo")):
                continue
            path = os.path.join(dirpath, fn)
            out.append((os.path.relpath(path, SRC).replace(os.sep, "/"), path))
    return out


def _entry_points(p: dict) -> str:
    scripts = p.get("scripts", {})
    if not scripts:
        return ""
    return "[console_scripts]\n" + "".join("%s = %s\n" % kv for kv in scripts.items())


def _dist_info_files(p: dict) -> Dict[str, bytes]:
    files = {
        "METADATA": _metadata(p).encode("utf-8"),
        "WHEEL": ("Wheel-Version: 1.0\nGenerator: trackcal_build\nRoot-Is-Purelib: true\n"
                  "Tag: %s\n" % TAG).encode(),
    }
    ep = _entry_points(p)
    if ep:
        files["entry_points.txt"] = ep.encode()
    return files


def _record_line(name: str, data: bytes) -> str:
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return "%s,sha256=%s,%d" % (name, digest, len(data))


# ---- PEP 517 hooks
def get_requires_for_build_wheel(config_settings: Optional[dict] = None) -> List[str]:
    return []


def get_requires_for_build_sdist(config_settings: Optional[dict] = None) -> List[str]:
    return []


def prepare_metadata_for_build_wheel(metadata_directory: str,
                                     config_settings: Optional[dict] = None) -> str:
    p = _project()
    di = "%s-%s.dist-info" % (_dist_name(p), p["version"])
    os.makedirs(os.path.join(metadata_directory, di), exist_ok=True)
    for name, data in _dist_info_files(p).items():
        with open(os.path.join(metadata_directory, di, name), "wb") as f:
            f.write(data)
    return di


def build_wheel(wheel_directory: str, config_settings: Optional[dict] = None,
                metadata_directory: Optional[str] = None) -> str:
    p = _project()
    base = "%s-%s" % (_dist_name(p), p["version"])
    di = base + ".dist-info"
    wheel_name = "%s-%s.whl" % (base, TAG)
    record = []
    with zipfile.ZipFile(os.path.join(wheel_directory, wheel_name), "w",
                         zipfile.ZIP_DEFLATED) as zf:
        for arc, path in _package_files():
            with open(path, "rb") as f:
                data = f.read()
            zf.writestr(arc, data)
            record.append(_record_line(arc, data))
        for name, data in _dist_info_files(p).items():
            zf.writestr("%s/%s" % (di, name), data)
            record.append(_record_line("%s/%s" % (di, name), data))
        record.append("%s/RECORD,," % di)
        zf.writestr("%s/RECORD" % di, "\n".join(record) + "\n")
    return wheel_name


def build_sdist(sdist_directory: str, config_settings: Optional[dict] = None) -> str:
    p = _project()
    base = "%s-%s" % (_dist_name(p), p["version"])
    name = base + ".tar.gz"
    with tarfile.open(os.path.join(sdist_directory, name), "w:gz") as tf:
        def add(rel: str) -> None:
            tf.add(os.path.join(ROOT, rel), arcname="%s/%s" % (base, rel), recursive=False)
        for rel in ("pyproject.toml", "README.md", "_build/trackcal_build.py"):
            if os.path.exists(os.path.join(ROOT, rel)):
                add(rel)
        for arc, _ in _package_files():
            add("src/" + arc)
        pkg_info = _metadata(p).encode("utf-8")
        ti = tarfile.TarInfo("%s/PKG-INFO" % base)
        ti.size = len(pkg_info)
        tf.addfile(ti, io.BytesIO(pkg_info))
    return name
