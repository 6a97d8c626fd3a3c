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
set(AVR_MCU atmega2560 CACHE STRING "avr-gcc -mmcu")
set(AVR_F_CPU 16000000L CACHE STRING "CPU clock, Hz")

set(_avr_common "-mmcu=${AVR_MCU} -DF_CPU=${AVR_F_CPU} -DARDUINO=10807 -DARDUINO_AVR_MEGA2560 -DARDUINO_ARCH_AVR -Os -ffunction-sections -fdata-sections")
set(CMAKE_C_FLAGS_INIT "${_avr_common}")
set(CMAKE_CXX_FLAGS_INIT "${_avr_common} -fno-exceptions -fno-rtti -fno-threadsafe-statics")
set(CMAKE_ASM_FLAGS_INIT "-mmcu=${AVR_MCU} -x assembler-with-cpp")
set(CMAKE_EXE_LINKER_FLAGS_INIT "-mmcu=${AVR_MCU} -Wl,--gc-sections")
