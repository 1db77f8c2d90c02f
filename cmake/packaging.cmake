# Installing splamd as a system service (`make install`, `cmake --install BUILD --prefix P`) and
# the Debian package (`make package`, CPack's DEB generator). Included from the top CMakeLists.txt
# after every target exists. What goes where, for a prefix P:
#   P/bin/*                                      executables (install(TARGETS) of each folder)
#   P/share/splamd/config/                       the configs the executables find from their place
#   P/lib/systemd/system/splamd.service          from systemd/splamd.service.in
#   P/lib/udev/rules.d/99-splamd-{hokuyo,p3dx}.rules  from systemd/*.rules.in
#   P/lib/sysusers.d/splamd.conf                 systemd/splamd.sysusers
#   P/share/splamd/systemd/                      README.md and the TCP drop-in example
#   SYSCONF/splamd/splamd.toml                   the editable config (a conffile in the package);
#                                                SYSCONF is /etc for P = /usr (Debian), else P/etc
# The unit and the rules name paths under P, and P is only known when installing (`--prefix`, and
# CPack installs with /usr whatever the build was configured with), so they are configured at
# install time, into BUILD/systemd/install/, then installed from there. Configuring the project
# writes the same files for CMAKE_INSTALL_PREFIX into BUILD/systemd/, to look at
# (`systemd-analyze security --offline=yes BUILD/systemd/splamd.service`).
include(GNUInstallDirs)

set(SPLAMD_SYSTEMD_TEMPLATES splamd.service 99-splamd-hokuyo.rules 99-splamd-p3dx.rules)

# Paths for the prefix in CMAKE_INSTALL_PREFIX, then the templates configured with them. The same
# text runs here (configure time) and in cmake_install.cmake (install time), hence a string.
# @SPLAMD_PREFIX@, @SPLAMD_BINDIR@, @SPLAMD_DATADIR@, @SPLAMD_CONFIG_FILE@ are the templates' names.
set(SPLAMD_CONFIGURE_SYSTEM_FILES [==[
  string(REGEX REPLACE "(.)/+$" "\\1" SPLAMD_PREFIX "${CMAKE_INSTALL_PREFIX}")
  if(SPLAMD_PREFIX STREQUAL "/")
    set(SPLAMD_PREFIX "")
  endif()
  if(IS_ABSOLUTE "${SPLAMD_SYSCONFDIR}")
    set(SPLAMD_SYSCONF_FULL "${SPLAMD_SYSCONFDIR}")
  elseif(SPLAMD_PREFIX STREQUAL "/usr" OR SPLAMD_PREFIX STREQUAL "")
    # What GNUInstallDirs does for /usr: the configuration of /usr's software lives in /etc.
    set(SPLAMD_SYSCONF_FULL "/${SPLAMD_SYSCONFDIR}")
  else()
    set(SPLAMD_SYSCONF_FULL "${SPLAMD_PREFIX}/${SPLAMD_SYSCONFDIR}")
  endif()
  set(SPLAMD_BINDIR "${SPLAMD_PREFIX}/bin")
  set(SPLAMD_DATADIR "${SPLAMD_PREFIX}/share/splamd")
  set(SPLAMD_CONFIG_FILE "${SPLAMD_SYSCONF_FULL}/splamd/splamd.toml")
  if(SPLAMD_PREFIX STREQUAL "")
    set(SPLAMD_PREFIX "/")
  endif()
  foreach(f IN LISTS SPLAMD_SYSTEMD_TEMPLATES)
    configure_file("${SPLAMD_SOURCE_DIR}/systemd/${f}.in" "${SPLAMD_SYSTEMD_OUT}/${f}" @ONLY)
  endforeach()
]==])

set(SPLAMD_SOURCE_DIR "${PROJECT_SOURCE_DIR}")
set(SPLAMD_SYSCONFDIR "${CMAKE_INSTALL_SYSCONFDIR}")
set(SPLAMD_SYSTEMD_OUT "${PROJECT_BINARY_DIR}/systemd")
cmake_language(EVAL CODE "${SPLAMD_CONFIGURE_SYSTEM_FILES}")  # an edited template reconfigures

# Install time: the configure-time values the text needs, then the text, then the files.
install(CODE "
  set(SPLAMD_SOURCE_DIR \"${PROJECT_SOURCE_DIR}\")
  set(SPLAMD_SYSCONFDIR \"${CMAKE_INSTALL_SYSCONFDIR}\")
  set(SPLAMD_SYSTEMD_TEMPLATES \"${SPLAMD_SYSTEMD_TEMPLATES}\")
  set(SPLAMD_SYSTEMD_OUT \"${PROJECT_BINARY_DIR}/systemd/install\")")
install(CODE "${SPLAMD_CONFIGURE_SYSTEM_FILES}")
install(CODE [==[
  # file(INSTALL) puts $DESTDIR in front of absolute destinations and records the install manifest.
  file(INSTALL DESTINATION "${CMAKE_INSTALL_PREFIX}/lib/systemd/system" TYPE FILE
       FILES "${SPLAMD_SYSTEMD_OUT}/splamd.service")
  file(INSTALL DESTINATION "${CMAKE_INSTALL_PREFIX}/lib/udev/rules.d" TYPE FILE
       FILES "${SPLAMD_SYSTEMD_OUT}/99-splamd-hokuyo.rules" "${SPLAMD_SYSTEMD_OUT}/99-splamd-p3dx.rules")

  # The editable config. Into a staging tree (DESTDIR: the package) it always goes; onto a live
  # system an existing, different file is the operator's and stays, the shipped one goes beside it.
  set(_shipped "${SPLAMD_SOURCE_DIR}/config/splamd.toml")
  get_filename_component(_config_dir "${SPLAMD_CONFIG_FILE}" DIRECTORY)
  set(_live "${SPLAMD_CONFIG_FILE}")
  if("$ENV{DESTDIR}" STREQUAL "" AND EXISTS "${_live}")
    execute_process(COMMAND "${CMAKE_COMMAND}" -E compare_files "${_shipped}" "${_live}" RESULT_VARIABLE _differs)
  else()
    set(_differs 0)
  endif()
  if(_differs)
    message(STATUS "Keeping the edited ${_live}; the shipped config goes to ${_live}.new")
    file(INSTALL DESTINATION "${_config_dir}" TYPE FILE FILES "${_shipped}" RENAME splamd.toml.new)
  else()
    file(INSTALL DESTINATION "${_config_dir}" TYPE FILE FILES "${_shipped}")
  endif()
]==])

install(FILES systemd/splamd.sysusers DESTINATION lib/sysusers.d RENAME splamd.conf)
install(FILES systemd/README.md systemd/splamd-tcp-arcos.conf DESTINATION share/splamd/systemd)

# The install test runs `cmake --install` on this build tree, which needs every installed
# executable built: the folders with install(TARGETS) are firmware_host/ and hil_mocks/.
if(TARGET test_firmware_host_install)
  foreach(dir firmware_host hil_mocks)
    get_property(targets DIRECTORY "${PROJECT_SOURCE_DIR}/${dir}" PROPERTY BUILDSYSTEM_TARGETS)
    foreach(t IN LISTS targets)
      get_target_property(type ${t} TYPE)
      if(type STREQUAL "EXECUTABLE")
        add_dependencies(test_firmware_host_install ${t})
      endif()
    endforeach()
  endforeach()
endif()

# ---- The Debian package: `cpack` in the build tree (make package) -> BUILD/splamd_<version>_amd64.deb
set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME splamd)
set(CPACK_PACKAGE_VERSION "${PROJECT_VERSION}")
set(CPACK_PACKAGE_CONTACT "splamd maintainers <splamd@localhost>")
set(CPACK_DEBIAN_PACKAGE_MAINTAINER "${CPACK_PACKAGE_CONTACT}")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "SPLAM daemon for a Pioneer P3DX robot with a Hokuyo URG-04LX laser")
set(CPACK_PACKAGE_DESCRIPTION
  "splamd explores an unknown building with a Sensor-based Random Tree while it localizes and maps\n"
  "with line and cubic B-spline features (Sanchez, Toriz, Zapata and Osorio). It drives a Pioneer\n"
  "P3DX over ARCOS and reads a Hokuyo URG-04LX over SCIP 2.0, as a sandboxed systemd service\n"
  "(splamd.service, not enabled on install) with udev rules for /dev/p3dx and /dev/urg.")
string(REPLACE ";" "" CPACK_PACKAGE_DESCRIPTION "${CPACK_PACKAGE_DESCRIPTION}")
set(CPACK_DEBIAN_PACKAGE_ARCHITECTURE amd64)
set(CPACK_DEBIAN_PACKAGE_SECTION misc)
set(CPACK_DEBIAN_PACKAGE_PRIORITY optional)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)  # <name>_<version>_<arch>.deb
set(CPACK_PACKAGE_DIRECTORY "${PROJECT_BINARY_DIR}")
# The package's paths are /usr (and /etc for the config), whatever prefix the build was configured
# with. SET_DESTDIR makes CPack install with CMAKE_INSTALL_PREFIX=/usr into a staging DESTDIR,
# so the unit and rules configured at install time name /usr, not the staging directory.
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_INSTALL_PREFIX /usr)
set(CPACK_SET_DESTDIR ON)
set(CPACK_STRIP_FILES ON)
# Run-time libraries from dpkg-shlibdeps (libusb, spdlog, fmt, libsystemd, ...); systemd for
# systemd-sysusers (the splamd user) and the unit; udev for the rules.
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_DEPENDS "systemd")
set(CPACK_DEBIAN_PACKAGE_RECOMMENDS "udev")

# Maintainer scripts and conffiles, written into the build tree.
set(_deb "${PROJECT_BINARY_DIR}/debian")
file(WRITE "${_deb}/conffiles" "/etc/splamd/splamd.toml\n")
file(WRITE "${_deb}/postinst" [==[#!/bin/sh
# splamd postinst: create the splamd user, load the udev rules, tell systemd about the unit.
# Each step is skipped when its tool or daemon is absent (a chroot, a container) and never fails
# the installation. The service is not enabled or started: the robot should not drive off because
# a package was installed (systemctl enable --now splamd).
set -e
if [ "$1" = configure ]; then
  if command -v systemd-sysusers >/dev/null 2>&1; then
    systemd-sysusers splamd.conf || echo "splamd: systemd-sysusers failed; create the splamd user by hand" >&2
  fi
  if command -v udevadm >/dev/null 2>&1 && [ -d /run/udev ]; then
    udevadm control --reload-rules || true
    udevadm trigger --subsystem-match=tty --subsystem-match=usb || true
  fi
  if [ -d /run/systemd/system ]; then
    systemctl daemon-reload || true
  fi
fi
exit 0
]==])
file(WRITE "${_deb}/prerm" [==[#!/bin/sh
# splamd prerm: stop the service before its files go (removal only; an upgrade restarts it itself).
set -e
if [ "$1" = remove ] && [ -d /run/systemd/system ]; then
  systemctl stop splamd.service || true
fi
exit 0
]==])
file(WRITE "${_deb}/postrm" [==[#!/bin/sh
# splamd postrm: forget the unit and the rules. The splamd user stays (its files may remain).
set -e
if [ "$1" = remove ] || [ "$1" = purge ]; then
  if [ -d /run/systemd/system ]; then
    systemctl daemon-reload || true
  fi
  if command -v udevadm >/dev/null 2>&1 && [ -d /run/udev ]; then
    udevadm control --reload-rules || true
  fi
fi
exit 0
]==])
set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA "${_deb}/conffiles;${_deb}/postinst;${_deb}/prerm;${_deb}/postrm")
# Maintainer scripts 0755, conffiles 0644, whatever the umask.
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION ON)

include(CPack)
