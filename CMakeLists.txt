cmake_minimum_required(VERSION 3.25)
project(splamd VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  # Benchmarks and the real-time paths are judged optimised; a plain configure must give that.
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

option(SPLAM_WERROR "Treat warnings as errors" OFF)
set(SPLAM_SANITIZE "" CACHE STRING "Sanitizers: empty, 'address,undefined' or 'thread'")

add_compile_options(-Wall -Wextra -Wpedantic)
if(SPLAM_WERROR)
  add_compile_options(-Werror)
endif()
if(SPLAM_SANITIZE)
  add_compile_options(-fsanitize=${SPLAM_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=${SPLAM_SANITIZE})
  add_compile_definitions(SPLAM_SANITIZED=1)
endif()

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

find_package(Threads REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(spdlog REQUIRED)
find_package(fmt REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(ZLIB REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBUSB REQUIRED IMPORTED_TARGET libusb-1.0)
pkg_check_modules(TOMLPP REQUIRED IMPORTED_TARGET tomlplusplus)
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
find_package(Catch2 2.13 REQUIRED)
find_package(benchmark QUIET)

# Configs are copied beside the executables (build/share/splamd/config), the same relative place
# as an installed prefix, so executables find them from their own location.
set(SPLAM_SHARE_DIR ${CMAKE_BINARY_DIR}/share/splamd)
add_custom_target(splam_config_copy ALL
  COMMAND ${CMAKE_COMMAND} -E copy_directory ${CMAKE_CURRENT_SOURCE_DIR}/config ${SPLAM_SHARE_DIR}/config
  COMMENT "Copying config/ to ${SPLAM_SHARE_DIR}/config")

add_subdirectory(core)
add_subdirectory(rt)
add_subdirectory(drivers)
add_subdirectory(hil_mocks)
add_subdirectory(firmware_host)

include(CTest)
if(BUILD_TESTING)
  add_subdirectory(tests)
endif()

install(DIRECTORY config/ DESTINATION share/splamd/config)
# The unit, udev rules, sysusers entry, /etc config and the Debian package (make install, make package).
include(cmake/packaging.cmake)
