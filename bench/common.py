"""What every comparison script under bench/ shares: where the repository is and which `eepnet`
binary to time. Run the scripts through `bench/run NAME`, which sets EEPNET_BIN."""

import os
import pathlib

ROOT = pathlib.Path(__file__).resolve().parent.parent


def eepnet_binary() -> str:
    """The `eepnet` binary to time: $EEPNET_BIN (bench/run builds the release one and sets it)."""
    exe = os.environ.get("EEPNET_BIN")
    if not exe:
        raise SystemExit("EEPNET_BIN is not set: run this script as `bench/run NAME` "
                         "(it builds the release eepnet and sets it), or set it yourself")
    if not os.access(exe, os.X_OK):
        raise SystemExit(f"EEPNET_BIN={exe} is not an executable")
    return exe
