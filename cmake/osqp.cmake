# OSQP 0.6.3 C library, compiled from its sources as a static PIC library ("vendored build").
# The sources (cmake/osqp_sources.cmake: URL and SHA-256) are fetched and checksum-verified by
# cmake/fetch_osqp.cmake into third_party/ when missing, never committed; the sdist carries them.
# We compile the listed sources ourselves instead of add_subdirectory(): OSQP's own CMakeLists wants an
# osqp_demo source the tarball lacks, routes printing through the Python C API when PYTHON is set, and asks
# for cmake_minimum_required(3.2), which CMake 4 refuses.
include("${CMAKE_CURRENT_LIST_DIR}/fetch_osqp.cmake")

set(_lbmpc_osqp_default_dir "${PROJECT_SOURCE_DIR}/third_party/${LBMPC_OSQP_SOURCE_SUBDIR}")
set(LBMPC_OSQP_SOURCE_DIR "${_lbmpc_osqp_default_dir}"
    CACHE PATH "OSQP 0.6.x C source tree (the osqp_sources folder of the osqp==0.6.7.post3 sdist)")
option(LBMPC_OSQP_DOWNLOAD "Download the OSQP sources into third_party/ when they are missing" ON)

if(NOT EXISTS "${LBMPC_OSQP_SOURCE_DIR}/src/osqp.c")
  if(LBMPC_OSQP_DOWNLOAD AND LBMPC_OSQP_SOURCE_DIR STREQUAL _lbmpc_osqp_default_dir)
    lbmpc_fetch_osqp("${PROJECT_SOURCE_DIR}/third_party")
  else()
    message(FATAL_ERROR
      "OSQP sources not found in LBMPC_OSQP_SOURCE_DIR='${LBMPC_OSQP_SOURCE_DIR}' (LBMPC_OSQP_DOWNLOAD="
      "${LBMPC_OSQP_DOWNLOAD}). Configure with -DLBMPC_OSQP_DOWNLOAD=ON and the default LBMPC_OSQP_SOURCE_DIR, "
      "run 'cmake -P cmake/fetch_osqp.cmake', or pass -DLBMPC_OSQP_SOURCE_DIR=<path>.")
  endif()
endif()

set(_osqp "${LBMPC_OSQP_SOURCE_DIR}")
set(_qdldl "${_osqp}/lin_sys/direct/qdldl")

# Configure headers: double precision, long long indices, printing on (to stdout, never used in the loop).
set(IS_LINUX ON)
set(PRINTING ON)
set(DLONG ON)
set(OSQP_CUSTOM_MEMORY "")
unset(OSQP_CUSTOM_MEMORY)
set(_osqp_gen "${CMAKE_CURRENT_BINARY_DIR}/osqp_generated")
configure_file("${_osqp}/configure/osqp_configure.h.in" "${_osqp_gen}/osqp_configure.h" @ONLY)
set(QDLDL_INT_TYPE "long long")
set(QDLDL_INT_TYPE_MAX "LLONG_MAX")
set(QDLDL_FLOAT_TYPE "double")
set(QDLDL_BOOL_TYPE "unsigned char")
configure_file("${_qdldl}/qdldl_sources/configure/qdldl_types.h.in" "${_osqp_gen}/qdldl_types.h" @ONLY)

add_library(osqp_vendored STATIC
  ${_osqp}/src/auxil.c
  ${_osqp}/src/cs.c
  ${_osqp}/src/ctrlc.c
  ${_osqp}/src/error.c
  ${_osqp}/src/kkt.c
  ${_osqp}/src/lin_alg.c
  ${_osqp}/src/lin_sys.c
  ${_osqp}/src/osqp.c
  ${_osqp}/src/polish.c
  ${_osqp}/src/proj.c
  ${_osqp}/src/scaling.c
  ${_osqp}/src/util.c
  ${_osqp}/lin_sys/lib_handler.c
  ${_qdldl}/qdldl_interface.c
  ${_qdldl}/qdldl_sources/src/qdldl.c
  ${_qdldl}/amd/src/amd_1.c
  ${_qdldl}/amd/src/amd_2.c
  ${_qdldl}/amd/src/amd_aat.c
  ${_qdldl}/amd/src/amd_control.c
  ${_qdldl}/amd/src/amd_defaults.c
  ${_qdldl}/amd/src/amd_info.c
  ${_qdldl}/amd/src/amd_order.c
  ${_qdldl}/amd/src/amd_post_tree.c
  ${_qdldl}/amd/src/amd_postorder.c
  ${_qdldl}/amd/src/amd_preprocess.c
  ${_qdldl}/amd/src/amd_valid.c
  ${_qdldl}/amd/src/SuiteSparse_config.c
)
# Installed (cmake --install) as liblbmpc_osqp.a, a link-only dependency of lbmpc::core: its headers stay private.
set_target_properties(osqp_vendored PROPERTIES POSITION_INDEPENDENT_CODE ON C_STANDARD 99
                                               OUTPUT_NAME lbmpc_osqp EXPORT_NAME osqp_vendored)
target_include_directories(osqp_vendored SYSTEM PUBLIC
  "$<BUILD_INTERFACE:${_osqp_gen}>" "$<BUILD_INTERFACE:${_osqp}/include>")
target_include_directories(osqp_vendored PRIVATE
  "${_osqp}/lin_sys" "${_qdldl}" "${_qdldl}/qdldl_sources/include" "${_qdldl}/amd/include")
target_compile_definitions(osqp_vendored PUBLIC DLONG)
# Third-party code: do not drown our -Wall -Wextra output in its warnings.
target_compile_options(osqp_vendored PRIVATE -w)
target_link_libraries(osqp_vendored PRIVATE ${CMAKE_DL_LIBS} m)
add_library(osqp::osqp ALIAS osqp_vendored)
