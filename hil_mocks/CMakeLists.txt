# splam_hil: the world model, the emulated P3DX and URG-04LX, the simulated robot of splamd --sim,
# the lockstep harness. A library only: it imports nothing above it (its executables, which read
# firmware_host's config and write its outputs, are firmware_host/main_*.cpp).
file(GLOB_RECURSE srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(splam_hil STATIC ${srcs})
target_include_directories(splam_hil PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(splam_hil PUBLIC splam_core splam_rt splam_drivers nlohmann_json::nlohmann_json)
