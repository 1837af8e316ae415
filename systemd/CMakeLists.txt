# Installs systemd/stereoflowd.service with its paths rewritten for the install prefix (the
# file in the source tree is written for the default prefix, /usr/local, and is what the
# tests verify), plus the service and capture documentation the unit points to.
include(GNUInstallDirs)
# lib/systemd/system, not GNUInstallDirs' LIBDIR: systemd searches /usr/local/lib/systemd/system
# and /usr/lib/systemd/system, never a multiarch lib/x86_64-linux-gnu.
set(STEREOFLOW_SYSTEMD_UNIT_DIR "lib/systemd/system" CACHE STRING
    "Where cmake --install puts stereoflowd.service (relative to the prefix, or absolute)")

install(CODE "
set(STEREOFLOW_UNIT_SOURCE \"${CMAKE_CURRENT_SOURCE_DIR}/stereoflowd.service\")
set(STEREOFLOW_UNIT_DIR \"${STEREOFLOW_SYSTEMD_UNIT_DIR}\")
set(STEREOFLOW_BINDIR \"${CMAKE_INSTALL_BINDIR}\")
set(STEREOFLOW_DOCDIR \"${CMAKE_INSTALL_DOCDIR}\")
")
install(SCRIPT ${CMAKE_CURRENT_SOURCE_DIR}/install_unit.cmake)
foreach(_doc service.md capture.md)
  if(EXISTS ${PROJECT_SOURCE_DIR}/docs/${_doc})
    install(FILES ${PROJECT_SOURCE_DIR}/docs/${_doc} DESTINATION ${CMAKE_INSTALL_DOCDIR})
  endif()
endforeach()
