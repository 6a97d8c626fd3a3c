# libFuzzer target for the host link's frame decoder and dispatch (firmware/fuzz/fuzz_link.cpp).
# Built with clang only when clang++ with libFuzzer is there; the rest of the build keeps its compiler.
#   cmake --build build/native --target fuzz-link      # build build/native/fuzz_link
#   cmake --build build/native --target fuzz-run       # a short bounded run (HTETRO_FUZZ_SECONDS, 20 s)
find_program(HTETRO_CLANGXX NAMES clang++ clang++-16 clang++-15 clang++-14)
if(NOT HTETRO_CLANGXX)
  message(STATUS "fuzz: clang++ not found, no fuzz targets")
  return()
endif()

set(HTETRO_FUZZ_SECONDS 20 CACHE STRING "length of the bounded fuzz run")
set(HTETRO_FUZZ_SOURCES
  ${CMAKE_SOURCE_DIR}/firmware/fuzz/fuzz_link.cpp
  ${CMAKE_SOURCE_DIR}/firmware/core/link.cpp
  ${CMAKE_SOURCE_DIR}/firmware/core/crc.cpp
  ${CMAKE_SOURCE_DIR}/firmware/core/frame_pass.cpp)
set(HTETRO_FUZZ_BIN ${CMAKE_BINARY_DIR}/fuzz_link)
add_custom_command(
  OUTPUT ${HTETRO_FUZZ_BIN}
  COMMAND ${HTETRO_CLANGXX} -std=c++14 -g -O1 -fno-exceptions -fno-rtti
          -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined
          -Wall -Wextra -Wshadow -Werror
          -I${CMAKE_SOURCE_DIR}/firmware/core ${HTETRO_FUZZ_SOURCES} -o ${HTETRO_FUZZ_BIN}
  DEPENDS ${HTETRO_FUZZ_SOURCES} ${CMAKE_SOURCE_DIR}/firmware/core/link.h
          ${CMAKE_SOURCE_DIR}/firmware/core/protocol_gen.h ${CMAKE_SOURCE_DIR}/firmware/core/protocol_runtime.h
          ${CMAKE_SOURCE_DIR}/firmware/core/app.h
  COMMENT "fuzz_link (clang, libFuzzer + ASan + UBSan)"
  VERBATIM)
add_custom_target(fuzz-link DEPENDS ${HTETRO_FUZZ_BIN})
add_custom_target(fuzz-run
  COMMAND ${CMAKE_SOURCE_DIR}/firmware/fuzz/run.sh ${HTETRO_FUZZ_BIN} ${HTETRO_FUZZ_SECONDS}
  DEPENDS ${HTETRO_FUZZ_BIN}
  USES_TERMINAL
  VERBATIM)
