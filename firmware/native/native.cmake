# Native (x86) targets: the core as a static library, the C API shared library
# that Python loads (htetro.native and the simulated robot), and the unit tests.
add_library(htetro_core STATIC ${HTETRO_CORE_SOURCES})
target_include_directories(htetro_core PUBLIC ${CMAKE_SOURCE_DIR}/firmware/core)
target_compile_options(htetro_core PRIVATE ${HTETRO_CORE_FLAGS} -fno-semantic-interposition)
set_target_properties(htetro_core PROPERTIES POSITION_INDEPENDENT_CODE ON)
# The twin polls the core 40000 times per simulated second: link-time inlining across the core and the
# simulated board, and no interposition (direct calls inside the library), about a third off its time.
include(CheckIPOSupported)
check_ipo_supported(RESULT HTETRO_IPO OUTPUT HTETRO_IPO_WHY LANGUAGES CXX)
set(HTETRO_FAST_CALLS -fno-semantic-interposition)

file(GLOB HTETRO_NATIVE_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/firmware/native/*.cpp)
add_library(htetro_native SHARED ${HTETRO_NATIVE_SOURCES})
target_link_libraries(htetro_native PRIVATE htetro_core)
# -ffp-contract=off: the twin's emulators must round as the Python reference does (no fused multiply-add).
target_compile_options(htetro_native PRIVATE -Wall -Wextra -ffp-contract=off ${HTETRO_FAST_CALLS})
target_link_options(htetro_native PRIVATE -Wl,-Bsymbolic)
if(HTETRO_IPO)
  set_target_properties(htetro_core htetro_native PROPERTIES INTERPROCEDURAL_OPTIMIZATION ON)
endif()
# Python finds the library inside the package (an editable install sees it at once); a wheel build
# (setup.py) takes it from its own build folder instead.
option(HTETRO_COPY_INTO_PACKAGE "copy the shared libraries into host/htetro/_native" ON)
if(HTETRO_COPY_INTO_PACKAGE)
  add_custom_command(TARGET htetro_native POST_BUILD
    COMMAND ${CMAKE_COMMAND} -E make_directory ${CMAKE_SOURCE_DIR}/host/htetro/_native
    COMMAND ${CMAKE_COMMAND} -E copy $<TARGET_FILE:htetro_native> ${CMAKE_SOURCE_DIR}/host/htetro/_native/)
endif()

file(GLOB HTETRO_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/tests/native/*.cpp)
find_path(DOCTEST_INCLUDE_DIR doctest/doctest.h REQUIRED)
add_executable(htetro_tests ${HTETRO_TEST_SOURCES})
target_include_directories(htetro_tests PRIVATE ${DOCTEST_INCLUDE_DIR} ${CMAKE_SOURCE_DIR}/tests/native)
target_compile_definitions(htetro_tests PRIVATE HTETRO_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
target_link_libraries(htetro_tests PRIVATE htetro_core)
# The simulated board's UART/EEPROM model is tested directly (tests/native/test_sim_board.cpp).
target_sources(htetro_tests PRIVATE ${CMAKE_SOURCE_DIR}/firmware/native/sim_board.cpp)
target_include_directories(htetro_tests PRIVATE ${CMAKE_SOURCE_DIR}/firmware/native)

# Benchmark: one LKM + RKM + BKM evaluation, counted by bench/kinematics_callgrind.py.
add_executable(htetro_kinematics_eval ${CMAKE_SOURCE_DIR}/bench/kinematics_eval.cpp)
target_link_libraries(htetro_kinematics_eval PRIVATE htetro_core)

# Optional pieces added by their own folders.
foreach(extra fuzz simavr)
  if(EXISTS ${CMAKE_SOURCE_DIR}/firmware/${extra}/${extra}.cmake)
    include(${CMAKE_SOURCE_DIR}/firmware/${extra}/${extra}.cmake)
  endif()
endforeach()
