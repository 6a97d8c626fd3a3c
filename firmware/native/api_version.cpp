// Exported so Python can check that it loaded a library built from this tree.
#include <stdint.h>

extern "C" uint32_t htetro_native_abi_version(void) { return 1u; }
