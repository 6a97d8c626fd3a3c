# CMake toolchain file for the ATmega2560 (Arduino Mega 2560) with Debian's avr-gcc.
#   cmake -S . -B build/avr -DCMAKE_TOOLCHAIN_FILE=firmware/cmake/avr-gcc.cmake
# Sets HTETRO_AVR so the top-level CMakeLists.txt includes firmware/arduino/avr.cmake.
set(CMAKE_SYSTEM_NAME Generic)
set(CMAKE_SYSTEM_PROCESSOR avr)

find_program(AVR_GCC avr-gcc REQUIRED)
find_program(AVR_GXX avr-g++ REQUIRED)
find_program(AVR_OBJCOPY avr-objcopy REQUIRED)
find_program(AVR_SIZE avr-size)
set(CMAKE_C_COMPILER ${AVR_GCC})
set(CMAKE_CXX_COMPILER ${AVR_GXX})
set(CMAKE_ASM_COMPILER ${AVR_GCC})
# No host libraries or programs from the target's point of view; a bare-metal link
# cannot make a test executable, so the compiler check builds a static library.
set(CMAKE_TRY_COMPILE_TARGET_TYPE STATIC_LIBRARY)
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)

set(HTETRO_AVR ON CACHE BOOL "Build the firmware for the ATmega2560" FORCE)

# The MCU, for the compiler checks; every other flag is added by firmware/arduino/avr.cmake at each
# configure, so an edit of firmware/build_flags.json (which PlatformIO reads too) reaches a build
# folder that exists (the *_FLAGS_INIT below are read only when a build folder is made).
include(${CMAKE_CURRENT_LIST_DIR}/build_flags.cmake)
htetro_build_flags(AVR_MCU avr mcu)
set(CMAKE_C_FLAGS_INIT "-mmcu=${AVR_MCU}")
set(CMAKE_CXX_FLAGS_INIT "-mmcu=${AVR_MCU}")
set(CMAKE_ASM_FLAGS_INIT "-mmcu=${AVR_MCU} -x assembler-with-cpp")
set(CMAKE_EXE_LINKER_FLAGS_INIT "-mmcu=${AVR_MCU}")
