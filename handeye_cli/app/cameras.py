"""``handeye cameras``: the cameras each installed camera backend sees, and the extras that are missing."""

from __future__ import annotations

import click

from handeye_cli.app.common import handle_errors


@click.command()
@handle_errors
def cameras() -> None:
    """List the Basler, RealSense and GenICam cameras connected (serial, model, resolutions).

    Each line's first word is the --camera source that opens the camera. A backend whose
    extra is not installed says which to install. GenICam cameras are looked for with the
    GenTL producers (.cti) on GENICAM_GENTL64_PATH. With PYLON_CAMEMU set, only pylon's
    emulated cameras are listed (docs/capture.md).
    """
    from handeye_cli.capture.cameras import list_all_cameras

    for listing in list_all_cameras():
        name = listing.backend.name
        if listing.missing is not None:
            click.echo(f"{name}: not installed; {listing.missing}")
            continue
        count = len(listing.cameras)
        click.echo(f"{name}: {count} camera{'' if count == 1 else 's'}")
        for info in listing.cameras:
            sizes = "".join(f", {size}" for size in info.resolutions)
            note = f"; {info.note}" if info.note else ""
            click.echo(f"  {info.source}  {info.model}, serial {info.serial}{sizes}{note}")
