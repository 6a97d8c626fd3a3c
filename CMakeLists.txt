# One build for every target of the firmware.
#   native (default):  cmake -S . -B build/native
#   ATmega2560:        cmake -S . -B build/avr -DCMAKE_TOOLCHAIN_FILE=firmware/cmake/avr-gcc.cmake
# The top-level Makefile wraps both; see README.md.
cmake_minimum_required(VERSION 3.19)  # string(JSON) for firmware/build_flags.json
project(htetro LANGUAGES C CXX)

# The compiler flags are written once, in firmware/build_flags.json (PlatformIO reads it too).
include(${CMAKE_SOURCE_DIR}/firmware/cmake/build_flags.cmake)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${HTETRO_BUILD_FLAGS_FILE})
htetro_build_flags(CMAKE_CXX_STANDARD cxx_standard)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

# The portable core: plain C++14, no heap, no exceptions, no RTTI, warnings are errors.
file(GLOB HTETRO_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/firmware/core/*.cpp)
htetro_build_flags(HTETRO_CORE_FLAGS core cxx)

# Build id in the hello: the commit the firmware is built from (0 outside git).
# Only firmware.cpp sees it, so a new commit recompiles one file.
execute_process(COMMAND git rev-parse --short=8 HEAD WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}
  OUTPUT_VARIABLE HTETRO_GIT_HEAD OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
if(HTETRO_GIT_HEAD MATCHES "^[0-9a-f]+$")
  set_source_files_properties(${CMAKE_SOURCE_DIR}/firmware/core/firmware.cpp PROPERTIES
    COMPILE_DEFINITIONS "HTETRO_BUILD_ID=0x${HTETRO_GIT_HEAD}ul")
endif()

if(HTETRO_AVR)
  include(${CMAKE_SOURCE_DIR}/firmware/arduino/avr.cmake)
else()
  include(${CMAKE_SOURCE_DIR}/firmware/native/native.cmake)
endif()
