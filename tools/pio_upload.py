# PlatformIO post-script: `pio run -e mega -t upload --upload-port socket://HOST:PORT` (or rfc2217://)
# for a Mega behind a network port, e.g. `htetro sim serve --avr --bootloader`. A TCP stream has no
# DTR, so the board is reset into its bootloader by RFC 2217 first (as `htetro flash` does), then the
# platform's avrdude uploads over `net:HOST:PORT`. Serial devices are left as they are.
import os
import sys

Import("env")  # type: ignore[name-defined]  # noqa: F821  (SCons)

port = env.subst("$UPLOAD_PORT")  # noqa: F821
if port.startswith(("socket://", "rfc2217://")):
    sys.path.insert(0, os.path.join(env.subst("$PROJECT_DIR"), "host"))  # noqa: F821
    from htetro._flash import network_address, reset_into_bootloader

    host, num = network_address(port)
    env.Replace(UPLOAD_PORT=f"net:{host}:{num}")  # noqa: F821
    env.Append(UPLOADERFLAGS=["-x", "snooze=100"])  # noqa: F821  (wait as the DTR toggle would)

    def _reset(*_args, **_kwargs):
        print(f"Resetting the board into its bootloader over rfc2217://{host}:{num}")
        reset_into_bootloader(host, num)

    env.AddPreAction("upload", _reset)  # noqa: F821
