// The chip this image is built for, written into its flash for `htetro flash` to check before
// uploading (host/htetro/_hexfile.py): an ATmega1280 image has the 2560's interrupt vectors too, so
// only the build can say which chip it meant. "htetro-chip:" then avr-gcc's device name, NUL.
// In flash only (PROGMEM, 23 bytes), no SRAM; the link keeps it under --gc-sections because it
// is named a root there (-Wl,--undefined=htetro_chip_marker in avr.cmake and platformio.ini).
#include <avr/pgmspace.h>

#define HTETRO_CHIP_STR2(x) #x
#define HTETRO_CHIP_STR(x) HTETRO_CHIP_STR2(x)

extern "C" {
extern const char htetro_chip_marker[] PROGMEM;
const char htetro_chip_marker[] PROGMEM __attribute__((used)) =
    "htetro-chip:" HTETRO_CHIP_STR(__AVR_DEVICE_NAME__);
}
