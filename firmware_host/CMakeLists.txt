# splam_host: config loading, log sinks, path discovery; executables from main_*.cpp
# (main_splam_offline.cpp -> splam-offline). The only folder that owns threads and exit codes.
file(GLOB_RECURSE srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
set(mains ${srcs})
list(FILTER srcs EXCLUDE REGEX "/main_[^/]*\\.cpp$")
list(FILTER mains INCLUDE REGEX "/main_[^/]*\\.cpp$")
add_library(splam_host STATIC ${srcs})
target_include_directories(splam_host PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(splam_host PUBLIC splam_core splam_rt splam_drivers splam_hil
  PkgConfig::TOMLPP nlohmann_json::nlohmann_json spdlog::spdlog fmt::fmt ZLIB::ZLIB)
foreach(m ${mains})
  get_filename_component(stem ${m} NAME_WE)
  string(REGEX REPLACE "^main_" "" exe ${stem})
  string(REPLACE "_" "-" exe ${exe})
  add_executable(${exe} ${m} $<TARGET_OBJECTS:splam_alloc_hook>)
  target_link_libraries(${exe} PRIVATE splam_host)
  add_dependencies(${exe} splam_config_copy)
  install(TARGETS ${exe} RUNTIME DESTINATION bin)
endforeach()
