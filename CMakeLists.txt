# One build for every target of the firmware.
#   native (default):  cmake -S . -B build/native
#   ATmega2560:        cmake -S . -B build/avr -DCMAKE_TOOLCHAIN_FILE=firmware/cmake/avr-gcc.cmake
# The top-level Makefile wraps both; see README.md.
cmake_minimum_required(VERSION 3.16)
project(htetro LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 14)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

# The portable core: plain C++14, no heap, no exceptions, no RTTI.
file(GLOB HTETRO_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/firmware/core/*.cpp)
set(HTETRO_CORE_FLAGS -fno-exceptions -fno-rtti -Wall -Wextra -Wshadow -Wdouble-promotion)

if(HTETRO_AVR)
  include(${CMAKE_SOURCE_DIR}/firmware/arduino/avr.cmake)
else()
  include(${CMAKE_SOURCE_DIR}/firmware/native/native.cmake)
endif()
