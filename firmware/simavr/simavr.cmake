# libhtetro_simavr.so: the harness that runs the real firmware.elf on libsimavr's ATmega2560,
# loaded by htetro.sim.avr_fut. Included by firmware/native/native.cmake when present; skipped
# with a message when libsimavr is not installed (Debian: simavr libsimavr-dev).
find_package(PkgConfig QUIET)
if(PKG_CONFIG_FOUND)
  pkg_check_modules(HTETRO_SIMAVR_PC QUIET simavr)
endif()
find_path(HTETRO_SIMAVR_INCLUDE_DIR simavr/sim_avr.h HINTS ${HTETRO_SIMAVR_PC_INCLUDEDIR})
find_library(HTETRO_SIMAVR_LIBRARY NAMES simavr HINTS ${HTETRO_SIMAVR_PC_LIBDIR})
if(NOT HTETRO_SIMAVR_INCLUDE_DIR OR NOT HTETRO_SIMAVR_LIBRARY)
  message(STATUS "htetro: libsimavr not found, the simavr back end (libhtetro_simavr) is not built")
  return()
endif()

add_library(htetro_simavr SHARED ${CMAKE_SOURCE_DIR}/firmware/simavr/harness.c)
set_target_properties(htetro_simavr PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON)
# simavr's headers include each other without the simavr/ prefix.
target_include_directories(htetro_simavr PRIVATE ${HTETRO_SIMAVR_INCLUDE_DIR} ${HTETRO_SIMAVR_INCLUDE_DIR}/simavr)
target_link_libraries(htetro_simavr PRIVATE ${HTETRO_SIMAVR_LIBRARY})
target_compile_options(htetro_simavr PRIVATE -Wall -Wextra -Werror -Wno-unused-parameter)
if(HTETRO_COPY_INTO_PACKAGE)
  add_custom_command(TARGET htetro_simavr POST_BUILD
    COMMAND ${CMAKE_COMMAND} -E make_directory ${CMAKE_SOURCE_DIR}/host/htetro/_native
    COMMAND ${CMAKE_COMMAND} -E copy $<TARGET_FILE:htetro_simavr> ${CMAKE_SOURCE_DIR}/host/htetro/_native/)
endif()
