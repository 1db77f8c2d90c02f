# splam_rt: lock-free ring, mailboxes, cyclic threads, clocks, real-time set-up, log ring.
file(GLOB_RECURSE srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(FILTER srcs EXCLUDE REGEX "/alloc_hook\\.cpp$")
add_library(splam_rt STATIC ${srcs})
target_include_directories(splam_rt PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(splam_rt PUBLIC Threads::Threads spdlog::spdlog fmt::fmt)

# The replaced global operator new/delete: an OBJECT library so that the linker always takes it
# (a static archive member defining only operator new would be skipped). Linked into every test
# binary and every executable, so both can count heap allocations on a path.
add_library(splam_alloc_hook OBJECT ${CMAKE_CURRENT_SOURCE_DIR}/alloc_hook.cpp)
target_include_directories(splam_alloc_hook PUBLIC ${PROJECT_SOURCE_DIR})
