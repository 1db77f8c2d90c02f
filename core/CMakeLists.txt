# splam_core: the algorithms, pure (no I/O, threads, clocks or logging).
file(GLOB_RECURSE srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(splam_core STATIC ${srcs})
target_include_directories(splam_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(splam_core PUBLIC Eigen3::Eigen)
