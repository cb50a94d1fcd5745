"""Build the example spring-damper FMU (FMI 2.0 co-simulation, Linux x86-64) from its C source.

    python profiles/hil/fmu-src/build_fmu.py OUT.fmu

compiles spring_damper.c with gcc against the FMI headers fmpy ships, and zips the shared
library with modelDescription.xml and the source into OUT.fmu (`make fmu` writes
profiles/hil/spring-damper.fmu, the FMU the shipped profile loads).
"""

import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import fmpy

SOURCE = Path(__file__).resolve().parent
IDENTIFIER = "spring_damper"


def build(out: Path) -> Path:
    """Compile and package the FMU at ``out``; returns ``out``."""
    headers = Path(fmpy.__file__).parent / "c-code"
    with tempfile.TemporaryDirectory() as scratch:
        library = Path(scratch) / f"{IDENTIFIER}.so"
        command = ["gcc", "-shared", "-fPIC", "-O2", "-std=c99", f"-I{headers}", str(SOURCE / f"{IDENTIFIER}.c"), "-o", str(library), "-lm"]
        subprocess.run(command, check=True)
        out.parent.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as fmu:
            fmu.write(SOURCE / "modelDescription.xml", "modelDescription.xml")
            fmu.write(library, f"binaries/linux64/{IDENTIFIER}.so")
            fmu.write(SOURCE / f"{IDENTIFIER}.c", f"sources/{IDENTIFIER}.c")
    return out


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: build_fmu.py OUT.fmu")
    print(build(Path(sys.argv[1])))
