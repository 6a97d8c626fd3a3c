# The ATmega2560 build: the portable core, the Arduino layer and the few Arduino core
# files it needs -> firmware.elf, firmware.hex and a size report.
# Included by the top-level CMakeLists.txt when HTETRO_AVR is set (the toolchain file
# firmware/cmake/avr-gcc.cmake sets it).

# Debian's arduino-core-avr; point ARDUINO_CORE_DIR elsewhere for another install.
find_path(ARDUINO_CORE_DIR Arduino.h
  HINTS ENV ARDUINO_CORE_DIR
  PATHS /usr/share/arduino/hardware/arduino/avr/cores/arduino
        /usr/local/share/arduino/hardware/arduino/avr/cores/arduino
        /opt/arduino/hardware/arduino/avr/cores/arduino
  NO_CMAKE_FIND_ROOT_PATH
  DOC "cores/arduino of the Arduino AVR core")
if(NOT ARDUINO_CORE_DIR)
  message(FATAL_ERROR "Arduino AVR core not found: install arduino-core-avr or set -DARDUINO_CORE_DIR=")
endif()
get_filename_component(_arduino_avr_root ${ARDUINO_CORE_DIR}/../.. ABSOLUTE)
find_path(ARDUINO_VARIANT_DIR pins_arduino.h
  PATHS ${_arduino_avr_root}/variants/mega
  NO_DEFAULT_PATH NO_CMAKE_FIND_ROOT_PATH
  DOC "variants/mega of the Arduino AVR core")
if(NOT ARDUINO_VARIANT_DIR)
  message(FATAL_ERROR "variants/mega not found next to ${ARDUINO_CORE_DIR}")
endif()
message(STATUS "Arduino core: ${ARDUINO_CORE_DIR}")

# Only what the firmware uses: init() and micros() (wiring.c, timer 0), the weak hooks
# they call (hooks.c), and __cxa_pure_virtual (abi.cpp). HardwareSerial is replaced by
# firmware/arduino/uart.cpp; WString.cpp does not compile with avr-gcc 5.4 and String
# is not used.
set(ARDUINO_CORE_SOURCES
  ${ARDUINO_CORE_DIR}/wiring.c
  ${ARDUINO_CORE_DIR}/wiring_digital.c
  ${ARDUINO_CORE_DIR}/hooks.c
  ${ARDUINO_CORE_DIR}/abi.cpp)
add_library(arduino_core STATIC ${ARDUINO_CORE_SOURCES})
target_include_directories(arduino_core PUBLIC ${ARDUINO_CORE_DIR} ${ARDUINO_VARIANT_DIR})
set_target_properties(arduino_core PROPERTIES CXX_EXTENSIONS ON C_STANDARD 11 C_EXTENSIONS ON)

# The portable core: no Arduino headers on its include path, warnings are errors.
add_library(htetro_core STATIC ${HTETRO_CORE_SOURCES})
target_include_directories(htetro_core PUBLIC ${CMAKE_SOURCE_DIR}/firmware/core)
target_compile_options(htetro_core PRIVATE ${HTETRO_CORE_FLAGS} -Werror)
# The board supplies the link's frame pass (firmware/arduino/frame_pass_avr.cpp, frame_pass.h).
target_compile_definitions(htetro_core PUBLIC HTETRO_BOARD_FRAME_PASS)
set_target_properties(htetro_core PROPERTIES CXX_EXTENSIONS ON)  # -std=gnu++14

file(GLOB HTETRO_AVR_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/firmware/arduino/*.cpp)
add_executable(firmware ${HTETRO_AVR_SOURCES})
set_target_properties(firmware PROPERTIES SUFFIX ".elf" CXX_EXTENSIONS ON)
target_compile_options(firmware PRIVATE ${HTETRO_CORE_FLAGS} -Werror)
target_link_libraries(firmware PRIVATE htetro_core arduino_core)
# The SRAM plan (firmware/arduino/sram.ini, also read by platformio.ini and the size report):
# .noinit (reset cause, warm-start marker) at one address for every build, just above the
# bootloader's variables, so what one firmware leaves there the next finds after a flash; the
# static data above it, the stack from the top.
file(STRINGS ${CMAKE_SOURCE_DIR}/firmware/arduino/sram.ini HTETRO_SRAM_LINES REGEX "^[a-z_]+ *=")
foreach(line IN LISTS HTETRO_SRAM_LINES)
  string(REGEX MATCH "^([a-z_]+) *= *([^ ;]+)" _match "${line}")
  set(HTETRO_SRAM_${CMAKE_MATCH_1} ${CMAKE_MATCH_2})
endforeach()
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/firmware/arduino/sram.ini)
target_link_options(firmware PRIVATE -Wl,-Map=${CMAKE_BINARY_DIR}/firmware.map
                    -Wl,--section-start=.noinit=${HTETRO_SRAM_noinit_address}
                    -Wl,--section-start=.data=${HTETRO_SRAM_data_address})

find_package(Python3 COMPONENTS Interpreter)
add_custom_command(TARGET firmware POST_BUILD
  COMMAND ${AVR_OBJCOPY} -O ihex -R .eeprom $<TARGET_FILE:firmware> ${CMAKE_BINARY_DIR}/firmware.hex
  COMMENT "firmware.hex")
if(Python3_Interpreter_FOUND)
  # Fails the build when static SRAM or flash exceed their budgets.
  add_custom_command(TARGET firmware POST_BUILD
    COMMAND ${Python3_EXECUTABLE} ${CMAKE_SOURCE_DIR}/tools/size_report.py --human
            --out ${CMAKE_BINARY_DIR}/size.json $<TARGET_FILE:firmware>
    COMMENT "size report")
endif()
add_custom_target(size
  COMMAND ${Python3_EXECUTABLE} ${CMAKE_SOURCE_DIR}/tools/size_report.py $<TARGET_FILE:firmware>
  DEPENDS firmware)

# Flash a Mega through its stk500v2 bootloader: cmake --build build/avr --target upload
find_program(AVRDUDE avrdude)
set(AVR_UPLOAD_PORT /dev/ttyACM0 CACHE STRING "serial port of the Mega for `upload`")
if(AVRDUDE)
  add_custom_target(upload
    COMMAND ${AVRDUDE} -p atmega2560 -c wiring -P ${AVR_UPLOAD_PORT} -b 115200 -D
            -U flash:w:${CMAKE_BINARY_DIR}/firmware.hex:i
    DEPENDS firmware
    COMMENT "avrdude -> ${AVR_UPLOAD_PORT}")
endif()
