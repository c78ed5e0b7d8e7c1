include(GNUInstallDirs)
install(FILES 99-r2dlidar.rules DESTINATION lib/udev/rules.d)
