"""
Export firmware and check it under QEMU
=======================================

Export the recommended controller (sliding mode on the robust surface, 1 kHz) as a firmware bundle
for the QEMU mps2-an386 board (Cortex-M4F) and, when the ARM toolchain and QEMU are installed, run
it and check it against the host (``make tools`` installs them on Debian/Ubuntu)::

    python examples/export_firmware.py [OUT]        # writes OUT/fw/, then make -C OUT/fw run check
"""

import shutil
import subprocess
import sys
from pathlib import Path

import twip_codegen as twip
from twip_codegen.firmware.export import export


def main(out="example-output"):
    bundle = Path(out) / "fw"
    if bundle.exists():
        shutil.rmtree(bundle)
    bundle.parent.mkdir(parents=True, exist_ok=True)      # export() writes into an existing folder
    design = twip.Plant("nxtway-gs", "physics-linear")
    ctrl = twip.SlidingMode.robust(design, spread=0.2, rate=1000.0)
    manifest = export(design.robot, ctrl, bundle, precision="float", rate=1000.0, t_end=4.0)
    print(f"wrote {bundle}: {manifest['precision']} controller at {manifest['rate_hz']:g} Hz, "
          f"{manifest['n_steps']} steps")
    checked = None
    if shutil.which("arm-none-eabi-gcc") and shutil.which("qemu-system-arm"):
        proc = subprocess.run(["make", "-s", "-C", str(bundle), "check"], capture_output=True, text=True)
        print(proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else proc.stderr)
        checked = proc.returncode == 0
    else:
        print("arm-none-eabi-gcc or qemu-system-arm missing: built the bundle only (see `make tools`)")
    return {"bundle": bundle, "manifest": manifest, "checked": checked}


if __name__ == "__main__":
    main(*sys.argv[1:])
