# CMake toolchain file for building OSQP (the `osqp-sys` crate, `cbfly-sim --features osqp`)
# without network access: OSQP's CMake fetches QDLDL from git with FetchContent; this points
# FetchContent at a local QDLDL source tree instead (CMake's documented offline override).
# `.cargo/config.toml` sets HOST_CMAKE_TOOLCHAIN_FILE to this file; scripts/fetch-qdldl puts
# the source tree (from the `qdldl` package on PyPI) where it looks by default.
if(DEFINED ENV{CBFLY_QDLDL_SRC})
  set(_cbfly_qdldl "$ENV{CBFLY_QDLDL_SRC}")
else()
  get_filename_component(_cbfly_qdldl "${CMAKE_CURRENT_LIST_DIR}/../target/qdldl-src" ABSOLUTE)
endif()
if(EXISTS "${_cbfly_qdldl}/CMakeLists.txt")
  set(FETCHCONTENT_SOURCE_DIR_QDLDL "${_cbfly_qdldl}" CACHE PATH "QDLDL source (offline)" FORCE)
endif()
