# libFuzzer targets (`make fuzz`, docs/fuzzing.md). A project of its own, configured only as
#   cmake -S tests/fuzz -B build-fuzz -DCMAKE_CXX_COMPILER=clang++ -DSPLAM_FUZZ=ON
# so the product's g++ build never sees it. It compiles only the sources the six targets need,
# every one instrumented for coverage, ASan and UBSan.
cmake_minimum_required(VERSION 3.25)
project(splam_fuzz LANGUAGES CXX)

option(SPLAM_FUZZ "Build the libFuzzer targets" OFF)
if(NOT SPLAM_FUZZ)
  message(FATAL_ERROR "tests/fuzz is only built with -DSPLAM_FUZZ=ON (make fuzz)")
endif()
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "libFuzzer needs clang (got ${CMAKE_CXX_COMPILER_ID}): -DCMAKE_CXX_COMPILER=clang++")
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()
get_filename_component(SPLAM_ROOT ${CMAKE_CURRENT_SOURCE_DIR}/../.. ABSOLUTE)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(nlohmann_json 3 REQUIRED)
find_package(ZLIB REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(TOMLPP REQUIRED IMPORTED_TARGET tomlplusplus)

# Coverage instrumentation everywhere; UB is fatal so libFuzzer keeps the input.
set(fuzz_sanitizers -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined
  -fno-omit-frame-pointer)
add_compile_options(-Wall -Wextra -Wpedantic ${fuzz_sanitizers})

# The project sources the targets reach, and nothing else (the rest of splam_host is not needed).
set(dep_srcs
  drivers/arcos/arcos_codec.cpp
  drivers/scip/scip_codec.cpp
  firmware_host/record/recording.cpp
  firmware_host/io/carmen_log.cpp
  firmware_host/io/section_carmen.cpp
  hil_mocks/world/world.cpp
  hil_mocks/world/free_space.cpp
  # what the config sections call to validate and name their values
  core/planner/srt_tree.cpp
  drivers/serial/serial_port.cpp
  hil_mocks/faults/fault_injector.cpp
  # and what those objects reference in turn
  core/geometry/pose2.cpp
  drivers/serial/fd_io.cpp
  drivers/serial/pty.cpp
  rt/clock.cpp
  rt/time_domain.cpp
)
file(GLOB config_srcs ${SPLAM_ROOT}/firmware_host/config/*.cpp)
list(TRANSFORM dep_srcs PREPEND ${SPLAM_ROOT}/)
add_library(splam_fuzz_deps STATIC ${dep_srcs} ${config_srcs})
target_include_directories(splam_fuzz_deps PUBLIC ${SPLAM_ROOT})
target_compile_definitions(splam_fuzz_deps PUBLIC SPLAMD_VERSION="fuzz")
# toml++ as the product links it: the system's compiled library, not instrumented. Its header-only
# form under UBSan stops at once on a known toml++ 3.3.0 bug (docs/fuzzing.md), which would hide
# everything behind it in the project's own loader.
target_link_libraries(splam_fuzz_deps PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json ZLIB::ZLIB
  PkgConfig::TOMLPP)

foreach(t arcos scip config world recording carmen)
  add_executable(fuzz_${t} fuzz_${t}.cpp)
  target_link_libraries(fuzz_${t} PRIVATE splam_fuzz_deps)
  target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer,address,undefined)
  set_target_properties(fuzz_${t} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
endforeach()

# Writes the recording seed with the project's own RecordingWriter (corpus/recording/).
add_executable(write_recording_seed write_recording_seed.cpp)
target_link_libraries(write_recording_seed PRIVATE splam_fuzz_deps)
target_link_options(write_recording_seed PRIVATE -fsanitize=address,undefined)
set_target_properties(write_recording_seed PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
