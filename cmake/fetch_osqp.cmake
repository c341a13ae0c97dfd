# Fetch the OSQP C sources named in cmake/osqp_sources.cmake: download the archive (unless it is already there),
# check its SHA-256, unpack it into <dir>/ and leave <dir>/${LBMPC_OSQP_SOURCE_SUBDIR}. Idempotent, safe against a
# concurrent run (file lock), and every failure stops with a message that says what to do.
#   configure:   include(cmake/fetch_osqp.cmake) then lbmpc_fetch_osqp(<dir>)   (cmake/osqp.cmake does this)
#   script mode: cmake -P cmake/fetch_osqp.cmake [-DLBMPC_THIRD_PARTY_DIR=<dir>]  (default: third_party/)
include("${CMAKE_CURRENT_LIST_DIR}/osqp_sources.cmake")

function(lbmpc_fetch_osqp third_party_dir)
  set(archive "${third_party_dir}/${LBMPC_OSQP_ARCHIVE_NAME}")
  set(marker "${third_party_dir}/${LBMPC_OSQP_SOURCE_SUBDIR}/src/osqp.c")
  if(EXISTS "${marker}")
    return()
  endif()
  file(MAKE_DIRECTORY "${third_party_dir}")
  file(LOCK "${third_party_dir}/.fetch.lock" GUARD FUNCTION TIMEOUT 600)
  if(EXISTS "${marker}")  # another configure finished it while we waited for the lock
    return()
  endif()

  if(NOT EXISTS "${archive}")
    message(STATUS "lbmpc: downloading the OSQP sources ${LBMPC_OSQP_ARCHIVE_URL}")
    file(DOWNLOAD "${LBMPC_OSQP_ARCHIVE_URL}" "${archive}.part" STATUS status TLS_VERIFY ON)
    list(GET status 0 code)
    if(NOT code EQUAL 0)
      list(GET status 1 reason)
      file(REMOVE "${archive}.part")
      message(FATAL_ERROR
        "lbmpc: could not download the OSQP sources (${reason}) from\n  ${LBMPC_OSQP_ARCHIVE_URL}\n"
        "Without network access: put that file at ${archive} and configure again, or pass "
        "-DLBMPC_OSQP_SOURCE_DIR=<an unpacked ${LBMPC_OSQP_SOURCE_SUBDIR} folder>.")
    endif()
    file(SHA256 "${archive}.part" actual)
    if(NOT actual STREQUAL LBMPC_OSQP_ARCHIVE_SHA256)
      file(REMOVE "${archive}.part")
      message(FATAL_ERROR
        "lbmpc: the OSQP sources downloaded from ${LBMPC_OSQP_ARCHIVE_URL} have SHA-256 ${actual}, expected "
        "${LBMPC_OSQP_ARCHIVE_SHA256} (cmake/osqp_sources.cmake): the download was altered or cut short. "
        "Nothing was kept; configure again to retry.")
    endif()
    file(RENAME "${archive}.part" "${archive}")
  endif()

  file(SHA256 "${archive}" actual)
  if(NOT actual STREQUAL LBMPC_OSQP_ARCHIVE_SHA256)
    message(FATAL_ERROR
      "lbmpc: ${archive} has SHA-256 ${actual}, expected ${LBMPC_OSQP_ARCHIVE_SHA256} "
      "(cmake/osqp_sources.cmake). Delete the file and configure again to download it anew.")
  endif()

  # Unpack next to the target and rename, so that an interrupted run never leaves a half-unpacked tree behind.
  set(staging "${third_party_dir}/.unpack")
  file(REMOVE_RECURSE "${staging}")
  file(ARCHIVE_EXTRACT INPUT "${archive}" DESTINATION "${staging}")
  string(REGEX REPLACE "/.*" "" top "${LBMPC_OSQP_SOURCE_SUBDIR}")
  if(NOT EXISTS "${staging}/${LBMPC_OSQP_SOURCE_SUBDIR}/src/osqp.c")
    message(FATAL_ERROR "lbmpc: ${archive} does not contain ${LBMPC_OSQP_SOURCE_SUBDIR}/src/osqp.c")
  endif()
  file(REMOVE_RECURSE "${third_party_dir}/${top}")
  file(RENAME "${staging}/${top}" "${third_party_dir}/${top}")
  file(REMOVE_RECURSE "${staging}")
  message(STATUS "lbmpc: OSQP sources ready in ${third_party_dir}/${LBMPC_OSQP_SOURCE_SUBDIR}")
endfunction()

if(CMAKE_SCRIPT_MODE_FILE STREQUAL CMAKE_CURRENT_LIST_FILE)
  if(NOT LBMPC_THIRD_PARTY_DIR)
    get_filename_component(LBMPC_THIRD_PARTY_DIR "${CMAKE_CURRENT_LIST_DIR}/../third_party" ABSOLUTE)
  endif()
  lbmpc_fetch_osqp("${LBMPC_THIRD_PARTY_DIR}")
endif()
