"""`pio test -e native` without PlatformIO's registry: its doctest runner, minus the download.

PlatformIO's doctest runner adds the registry's doctest library to every build. Offline
(tools/pio_local.sh sets `test_framework = custom`) the project's extra config names a local
doctest instead, and this runner parses the output exactly as the stock one does.
"""

from platformio.test.runners.doctest import DoctestTestRunner


class CustomTestRunner(DoctestTestRunner):
    EXTRA_LIB_DEPS = None
