# Runs at install time (install(SCRIPT) from systemd/CMakeLists.txt), because only then is the
# prefix final (`cmake --install build --prefix /opt/stereoflow`). Writes the unit with
# ExecStart= and Documentation= pointing into that prefix.
if(IS_ABSOLUTE "${STEREOFLOW_UNIT_DIR}")
  set(_dir "${STEREOFLOW_UNIT_DIR}")
else()
  set(_dir "${CMAKE_INSTALL_PREFIX}/${STEREOFLOW_UNIT_DIR}")
endif()
file(READ "${STEREOFLOW_UNIT_SOURCE}" _unit)
string(REPLACE "/usr/local/bin/stereoflowd" "${CMAKE_INSTALL_PREFIX}/${STEREOFLOW_BINDIR}/stereoflowd" _unit "${_unit}")
string(REPLACE "file:/usr/local/share/doc/stereoflow/" "file:${CMAKE_INSTALL_PREFIX}/${STEREOFLOW_DOCDIR}/" _unit "${_unit}")
set(_dest "$ENV{DESTDIR}${_dir}/stereoflowd.service")
message(STATUS "Installing: ${_dest}")
file(MAKE_DIRECTORY "$ENV{DESTDIR}${_dir}")
file(WRITE "${_dest}" "${_unit}")
list(APPEND CMAKE_INSTALL_MANIFEST_FILES "${_dest}")
