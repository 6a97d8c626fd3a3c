# The firmware's compiler flags from firmware/build_flags.json, the one place they are written
# (PlatformIO reads the same file: tools/pio_flags.py). Included by the toolchain file and by the
# top-level CMakeLists.txt; a change of the file reconfigures the build.
#   htetro_build_flags(OUT core cxx)     -> OUT: the list at "core"."cxx"
#   htetro_build_flags(OUT avr mcu)      -> OUT: the string at "avr"."mcu"
set(HTETRO_BUILD_FLAGS_FILE ${CMAKE_CURRENT_LIST_DIR}/../build_flags.json)
file(READ ${HTETRO_BUILD_FLAGS_FILE} HTETRO_BUILD_FLAGS_JSON)

function(htetro_build_flags out)
  string(JSON kind TYPE "${HTETRO_BUILD_FLAGS_JSON}" ${ARGN})
  if(NOT kind STREQUAL "ARRAY")
    string(JSON value GET "${HTETRO_BUILD_FLAGS_JSON}" ${ARGN})
    set(${out} "${value}" PARENT_SCOPE)
    return()
  endif()
  string(JSON count LENGTH "${HTETRO_BUILD_FLAGS_JSON}" ${ARGN})
  set(items)
  if(count GREATER 0)
    math(EXPR last "${count} - 1")
    foreach(i RANGE ${last})
      string(JSON item GET "${HTETRO_BUILD_FLAGS_JSON}" ${ARGN} ${i})
      list(APPEND items "${item}")
    endforeach()
  endif()
  set(${out} "${items}" PARENT_SCOPE)
endfunction()
