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
