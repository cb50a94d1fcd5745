"""Build the example spring-damper FMU (co-simulation, Linux x86-64) from its C source.

    python profiles/hil/fmu-src/build_fmu.py OUT.fmu [--fmi 3]

compiles spring_damper.c (FMI 2.0, the default) or spring_damper_fmi3.c (FMI 3.0), both over the
one model in spring_damper_model.h, with gcc against the FMI headers fmpy ships, and zips the
shared library with its model description and the source into OUT.fmu (`make fmu` writes
profiles/hil/spring-damper.fmu and profiles/hil/spring-damper-fmi3.fmu, the FMUs the shipped
profiles load).
"""

import argparse
import subprocess
import tempfile
import zipfile
from pathlib import Path

import fmpy

SOURCE = Path(__file__).resolve().parent
IDENTIFIER = "spring_damper"
MODEL = "spring_damper_model.h"
#: Per FMI version: the C source, the model description and the platform folder of the binary.
BUILDS = {
    "2": ("spring_damper.c", "modelDescription.xml", "linux64"),
    "3": ("spring_damper_fmi3.c", "modelDescription-fmi3.xml", "x86_64-linux"),
}


def build(out: Path, fmi: str = "2") -> Path:
    """Compile and package the FMU of FMI version ``fmi`` ("2" or "3") at ``out``; returns ``out``."""
    source, description, platform = BUILDS[fmi]
    headers = Path(fmpy.__file__).parent / "c-code"
    with tempfile.TemporaryDirectory() as scratch:
        library = Path(scratch) / f"{IDENTIFIER}.so"
        command = ["gcc", "-shared", "-fPIC", "-O2", "-std=c99", f"-I{headers}", str(SOURCE / source), "-o", str(library), "-lm"]
        subprocess.run(command, check=True)
        out.parent.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as fmu:
            fmu.write(SOURCE / description, "modelDescription.xml")
            fmu.write(library, f"binaries/{platform}/{IDENTIFIER}.so")
            fmu.write(SOURCE / source, f"sources/{source}")
            fmu.write(SOURCE / MODEL, f"sources/{MODEL}")
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="Build the example spring-damper FMU from its C source.")
    parser.add_argument("out", type=Path, help="the .fmu file to write")
    parser.add_argument("--fmi", choices=sorted(BUILDS), default="2", help="the FMI version (default 2)")
    arguments = parser.parse_args()
    print(build(arguments.out, arguments.fmi))
