# tests/ mirrors the source tree: every folder holding *.cpp (tests/core/spline, tests/rt, ...)
# becomes one Catch2 executable, test_<path> (test_core_spline, test_rt), whose TEST_CASEs are
# registered one by one with ctest and labelled with the top folder (core, rt, drivers, hil_mocks, firmware_host).
# A test that needs ../shared/data and finds it absent exits with 77, which ctest shows as skipped.
include(${Catch2_DIR}/Catch.cmake OPTIONAL RESULT_VARIABLE catch_cmake)
if(NOT catch_cmake)
  include(Catch)
endif()

add_library(splam_test_support STATIC ${CMAKE_CURRENT_SOURCE_DIR}/support/shared_data.cpp)
target_include_directories(splam_test_support PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_definitions(splam_test_support PUBLIC
  SPLAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}" SPLAM_BINARY_DIR="${PROJECT_BINARY_DIR}")
target_link_libraries(splam_test_support PUBLIC Catch2::Catch2)

file(GLOB_RECURSE test_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER test_srcs EXCLUDE REGEX "/(support|bench|fuzz)/")
set(test_dirs "")
foreach(f ${test_srcs})
  get_filename_component(d ${f} DIRECTORY)
  list(APPEND test_dirs ${d})
endforeach()
list(REMOVE_DUPLICATES test_dirs)

# Under sanitizers (make test SANITIZE=1 or TSAN=1) two kinds are left out, run by the plain
# build's make test: [long], whole explorations of minutes, and [paced], wall-clock runs at a
# --speed a sanitized build cannot keep up with.
set(test_spec "")
if(SPLAM_SANITIZE)
  set(test_spec "~[.]~[long]~[paced]")  # an exclusion alone would pick the hidden [.] tests too
endif()

foreach(d ${test_dirs})
  file(RELATIVE_PATH rel ${CMAKE_CURRENT_SOURCE_DIR} ${d})
  string(REPLACE "/" "_" name ${rel})
  string(REGEX MATCH "^[^/]+" label ${rel})
  file(GLOB srcs CONFIGURE_DEPENDS ${d}/*.cpp)
  add_executable(test_${name} ${srcs} $<TARGET_OBJECTS:splam_alloc_hook>)
  set_target_properties(test_${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  target_link_libraries(test_${name} PRIVATE splam_test_support Catch2::Catch2WithMain
    splam_host splam_hil splam_drivers splam_rt splam_core)
  add_dependencies(test_${name} splam_config_copy)
  catch_discover_tests(test_${name}
    TEST_SPEC ${test_spec}
    TEST_PREFIX "${rel}: "
    PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 600 LABELS "${label}"
    EXTRA_ARGS --warn NoAssertions)
endforeach()

# A ';' in a test's name splits it into two ctest entries that match nothing and pass empty
# (Catch2 2.13 takes one --warn, NoAssertions above, so NoTests cannot guard it): refused here.
add_test(NAME "tests: no TEST_CASE name holds a semicolon"
  COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/support/check_test_names.sh ${CMAKE_CURRENT_SOURCE_DIR})

add_subdirectory(bench)
