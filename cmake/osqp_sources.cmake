# The one definition of the OSQP sources the build compiles: the C sources of OSQP 0.6.3 inside the
# osqp==0.6.7.post3 source distribution on PyPI. Read by cmake/osqp.cmake (configure) and cmake/fetch_osqp.cmake
# (script mode, `make osqp-sources`). Changing the version means changing all four lines together.
set(LBMPC_OSQP_ARCHIVE_NAME "osqp-0.6.7.post3.tar.gz")
set(LBMPC_OSQP_ARCHIVE_URL
    "https://files.pythonhosted.org/packages/74/35/45d4d1832b31d207f83e0f9734d041be125fb4f0dff49413674bd1b08032/osqp-0.6.7.post3.tar.gz")
set(LBMPC_OSQP_ARCHIVE_SHA256 "b0c5e0a721f21c9724097a4fd50108304d296468d124e16f34ac67046f7020e1")
set(LBMPC_OSQP_SOURCE_SUBDIR "osqp-0.6.7.post3/osqp_sources")  # inside the unpacked archive
