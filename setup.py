"""Build hook: the fusion kernels compiled ahead of time into ``auvnav.fusion._aot_fusion`` (the rest is in
pyproject.toml).

``pip install .`` and ``pip install -e .`` build the extension module by running ``src/auvnav/fusion/_aot.py`` in a
fresh interpreter of the build environment (numba's ``pycc`` and the system's C compiler; about 30 s of CPU). When
that fails (no C compiler, another platform) the install goes on without it and auvnav uses numba's JIT (it says
so on each run). ``AUVNAV_AOT=0`` skips the build.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

NAME = "auvnav.fusion._aot_fusion"
HERE = Path(__file__).resolve().parent


class BuildAot(build_ext):
    """``build_ext`` that builds the ahead-of-time module with auvnav's own builder (not from C sources)."""

    def build_extension(self, ext: Extension) -> None:
        if ext.name != NAME:
            super().build_extension(ext)
            return
        out = Path(self.get_ext_fullpath(ext.name))
        out.unlink(missing_ok=True)  # a module left in build/ by an earlier build is not this one
        if os.environ.get("AUVNAV_AOT", "1").strip() == "0":
            print(f"auvnav: AUVNAV_AOT=0, not building {NAME} (the fusion kernels will use numba's JIT)")
            return
        out.parent.mkdir(parents=True, exist_ok=True)
        print(f"auvnav: compiling the fusion kernels ahead of time into {out} (about 30 s of CPU)")
        cmd = [sys.executable, str(HERE / "src" / "auvnav" / "fusion" / "_aot.py"), str(out)]
        r = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if r.returncode != 0 or not out.is_file():
            tail = (r.stderr or r.stdout).strip().splitlines()[-5:]
            print(
                f"auvnav: WARNING: the ahead-of-time build failed (exit {r.returncode}); the fusion kernels will "
                "use numba's JIT (a first run compiles them, about 25 s of CPU):\n  " + "\n  ".join(tail),
                file=sys.stderr,
            )


setup(
    ext_modules=[Extension(NAME, sources=[], optional=True)],
    cmdclass={"build_ext": BuildAot},
)
