# systemd units, sysusers.d and udev rules for r2dlidard. The directories are relative to the
# install prefix (systemd, systemd-sysusers and udev all search /usr/local/lib/… as well as
# /usr/lib/…); packagers override them, e.g. -DR2D_SYSTEMD_UNIT_DIR=/usr/lib/systemd/system.
include(GNUInstallDirs)
set(R2D_SYSTEMD_UNIT_DIR "lib/systemd/system" CACHE STRING "Where the systemd units are installed")
set(R2D_SYSUSERS_DIR "lib/sysusers.d" CACHE STRING "Where the sysusers.d file is installed")
set(R2D_UDEV_RULES_DIR "lib/udev/rules.d" CACHE STRING "Where the udev rules are installed")

# Component "systemd": `cmake --install build --component systemd` installs these alone.
# ExecStart= needs the absolute path of the installed daemon.
set(R2D_INSTALL_FULL_BINDIR "${CMAKE_INSTALL_FULL_BINDIR}")
configure_file(r2dlidard.service.in ${CMAKE_CURRENT_BINARY_DIR}/r2dlidard.service @ONLY)

install(FILES ${CMAKE_CURRENT_BINARY_DIR}/r2dlidard.service r2dlidard.socket DESTINATION ${R2D_SYSTEMD_UNIT_DIR} COMPONENT systemd)
install(FILES r2dlidard.sysusers DESTINATION ${R2D_SYSUSERS_DIR} RENAME r2dlidard.conf COMPONENT systemd)
install(FILES 60-r2dlidard.rules DESTINATION ${R2D_UDEV_RULES_DIR} COMPONENT systemd)

# The robot's configuration, where ExecStart= (--config %E/r2dlidard/r2dlidard.toml) reads it: %E
# is /etc. A relative CMAKE_INSTALL_SYSCONFDIR (GNUInstallDirs' "etc") is resolved at install time
# as GNUInstallDirs resolves it: /etc under the prefix /usr, <prefix>/etc otherwise (so under the
# default /usr/local, the service needs --config pointed there, or -DCMAKE_INSTALL_SYSCONFDIR=/etc).
# An existing file is the operator's and is kept (a reinstall must not undo a tuned installation);
# the shipped one then lands beside it as r2dlidard.toml.default.
set(R2D_CONFIG_INSTALL_DIR "${CMAKE_INSTALL_SYSCONFDIR}/r2dlidard")
set(R2D_CONFIG_SOURCE "${PROJECT_SOURCE_DIR}/config/r2dlidard.toml")
install(CODE "
  set(r2d_dir \"${R2D_CONFIG_INSTALL_DIR}\")
  if(NOT IS_ABSOLUTE \"\${r2d_dir}\")
    if(\"\${CMAKE_INSTALL_PREFIX}\" STREQUAL \"/usr\")
      set(r2d_dir \"/\${r2d_dir}\")
    else()
      set(r2d_dir \"\${CMAKE_INSTALL_PREFIX}/\${r2d_dir}\")
    endif()
  endif()
  # file(INSTALL) prepends DESTDIR itself; the existence check must do it by hand.
  if(EXISTS \"\$ENV{DESTDIR}\${r2d_dir}/r2dlidard.toml\")
    message(STATUS \"Keeping: \$ENV{DESTDIR}\${r2d_dir}/r2dlidard.toml (the shipped default: r2dlidard.toml.default)\")
    file(INSTALL \"${R2D_CONFIG_SOURCE}\" DESTINATION \"\${r2d_dir}\" RENAME r2dlidard.toml.default)
  else()
    file(INSTALL \"${R2D_CONFIG_SOURCE}\" DESTINATION \"\${r2d_dir}\")
  endif()
" COMPONENT systemd)
