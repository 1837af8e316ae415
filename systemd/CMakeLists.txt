# Installs systemd/stereoflowd.service with its paths rewritten for this install prefix (the
# file in the source tree is written for the default prefix, /usr/local, and is what the
# tests verify), plus the service and capture documentation the unit points to.
include(GNUInstallDirs)
# lib/systemd/system, not GNUInstallDirs' LIBDIR: systemd searches /usr/local/lib/systemd/system
# and /usr/lib/systemd/system, never a multiarch lib/x86_64-linux-gnu.
set(STEREOFLOW_SYSTEMD_UNIT_DIR "lib/systemd/system" CACHE STRING
    "Where cmake --install puts stereoflowd.service (relative to the prefix, or absolute)")

set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/stereoflowd.service)
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/stereoflowd.service _unit)
string(REPLACE "/usr/local/bin/stereoflowd" "${CMAKE_INSTALL_FULL_BINDIR}/stereoflowd" _unit "${_unit}")
string(REPLACE "file:/usr/local/share/doc/stereoflow/" "file:${CMAKE_INSTALL_FULL_DOCDIR}/" _unit "${_unit}")
file(CONFIGURE OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/stereoflowd.service CONTENT "${_unit}" @ONLY)

install(FILES ${CMAKE_CURRENT_BINARY_DIR}/stereoflowd.service DESTINATION ${STEREOFLOW_SYSTEMD_UNIT_DIR})
foreach(_doc service.md capture.md)
  if(EXISTS ${PROJECT_SOURCE_DIR}/docs/${_doc})
    install(FILES ${PROJECT_SOURCE_DIR}/docs/${_doc} DESTINATION ${CMAKE_INSTALL_DOCDIR})
  endif()
endforeach()
