# splam_drivers: byte codecs (pure), termios port, pty helper, libusb discovery, device clients.
file(GLOB_RECURSE srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(splam_drivers STATIC ${srcs})
target_include_directories(splam_drivers PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(splam_drivers PUBLIC splam_core splam_rt PkgConfig::LIBUSB util)
