"""Regenerate python/lbmpc/_core.pyi from the built module (needs pybind11-stubgen: pip install pybind11-stubgen)."""

import re
import subprocess

subprocess.run([".venv/bin/pybind11-stubgen", "lbmpc._core", "-o", "build/stubs"], check=True, capture_output=True)
s = open("build/stubs/lbmpc/_core.pyi").read()
s = s.replace("typing.SupportsFloat | typing.SupportsIndex", "float")
s = s.replace("typing.SupportsInt | typing.SupportsIndex", "int")
s = re.sub(r'typing\.Annotated\[numpy\.typing\.NDArray\[numpy\.float64\], "\[[^\]]*\]"\]', "NDArray[np.float64]", s)
s = s.replace("typing.Any", "ArrayLike")
s = re.sub(r"settings: MpcSettings = <[^>]*>", "settings: MpcSettings = ...", s)
s = re.sub(r"^import numpy\n", "", s, flags=re.M)
s = re.sub(r"^import numpy.typing\n", "", s, flags=re.M)
s = re.sub(
    r"^import typing\n",
    "import typing\n\nimport numpy as np\nfrom numpy.typing import ArrayLike, NDArray\n",
    s,
    count=1,
    flags=re.M,
)
header = (
    '"""Type stubs of lbmpc._core (generated from the bindings by pybind11-stubgen, then simplified; see\n'
    "scripts/make_stub.py). Array arguments accept anything numpy converts to float64 of the documented shape."
    '"""\n'
)
s = re.sub(r'^""".*?"""\n', "", s, count=1, flags=re.S)
open("python/lbmpc/_core.pyi", "w").write(header + s)
subprocess.run([".venv/bin/ruff", "check", "--fix", "-q", "python/lbmpc/_core.pyi"], check=False)
subprocess.run([".venv/bin/ruff", "format", "-q", "python/lbmpc/_core.pyi"], check=True)
