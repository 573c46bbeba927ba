"""Compile the hot path (rtctl.native.HOT_PATH) to C with mypyc, in place.

    pip install -e '.[native]'        # mypy (mypyc) and setuptools; also needs a C compiler
    python tools/build_native.py      # under a minute; then every rtctl command uses it
    python tools/build_native.py --clean

The same typed source, compiled: results are bit-identical to the interpreted run (tests/
test_native.py holds that), only faster. Each module's C extension is written beside its .py
file, where Python prefers it, and the sources' hashes to build/native-manifest.json: a
module edited after the build makes rtctl refuse to run until it is rebuilt or cleaned
(rtctl.native.check_fresh). Why mypyc: the code is already mypy --strict clean, which is its
input, so nothing is rewritten in another language and both forms stay the same lines.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

from rtctl.native import HOT_PATH, MANIFEST, ROOT, source_hash, source_path


def built_files() -> list[Path]:
    """Every extension a build left in the tree: the modules' and mypyc's shared runtime."""
    found: list[Path] = []
    for module in HOT_PATH:
        path = source_path(module)
        found += path.parent.glob(f"{path.stem}.*.so")
    return found + list(ROOT.glob("*__mypyc.*.so"))


def clean() -> None:
    for path in built_files():
        path.unlink()
    MANIFEST.unlink(missing_ok=True)


def build() -> None:
    try:
        from mypyc.build import mypycify
        from setuptools import setup
    except ImportError:
        sys.exit("build_native: needs mypy and setuptools: pip install -e '.[native]'")
    clean()
    sources = [str(source_path(m).relative_to(ROOT)) for m in HOT_PATH]
    # Hashed before compiling: a source edited while the build runs is then stale, not trusted.
    hashes = {m: source_hash(m) for m in HOT_PATH}
    with tempfile.TemporaryDirectory() as tmp:
        setup(
            name="rtctl-native",
            packages=[],
            py_modules=[],
            script_args=["-q", "build_ext", "--inplace", "--build-temp", tmp, "--build-lib", tmp],
            ext_modules=mypycify(sources, opt_level="3", target_dir=str(Path(tmp) / "c")),
        )
    MANIFEST.parent.mkdir(exist_ok=True)
    MANIFEST.write_text(json.dumps(hashes, indent=1) + "\n")
    print(f"compiled {len(HOT_PATH)} modules; {len(built_files())} extensions in the tree")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clean", action="store_true", help="remove the compiled modules")
    args = parser.parse_args()
    os.chdir(ROOT)  # setuptools and mypyc work relative to the tree
    if args.clean:
        clean()
        print("removed the compiled modules: the hot path runs interpreted")
    else:
        build()


if __name__ == "__main__":
    main()
