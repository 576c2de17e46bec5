# Frazil transport: the v1 wire contract in C++ (frazil::proto) and Zenoh (frazil::zenoh).
#
# Used from engine/CMakeLists.txt as add_subdirectory(transport) behind FRAZIL_WITH_ZENOH,
# or standalone through tests/standalone/CMakeLists.txt. Targets:
#   frazil::proto  header-only: flatc-generated headers of proto/v1 (generated at build
#                  time, never committed) + frazil/wire.hpp + frazil/keys.hpp
#   frazil::zenoh  the Rust crate frazil_zenoh (official zenoh 1.10.2, built by cargo as a
#                  static library) + frazil/zenoh_c_abi.h + frazil/zenoh.hpp
cmake_minimum_required(VERSION 3.25)

if(NOT DEFINED PROJECT_NAME)
  project(frazil_transport LANGUAGES CXX)
  set(CMAKE_CXX_STANDARD 20)
  set(CMAKE_CXX_STANDARD_REQUIRED ON)
endif()

set(FRAZIL_PROTO_DIR ${CMAKE_CURRENT_SOURCE_DIR}/../../proto CACHE PATH "The proto/ directory (v1 schemas, wire examples)")
# cargo's target dir defaults to the build dir (nothing lands in the source tree); point
# it at a shared directory to reuse a previous zenoh build (it takes minutes).
set(FRAZIL_CARGO_TARGET_DIR ${CMAKE_CURRENT_BINARY_DIR}/cargo CACHE PATH "cargo --target-dir for frazil_zenoh")
# The dev machines have 2 cores shared between builds; raise on bigger machines.
set(FRAZIL_CARGO_JOBS 2 CACHE STRING "cargo -j for the frazil_zenoh build")
option(FRAZIL_TRANSPORT_TESTS "Build the transport tests (needs GTest)" ON)

find_package(Threads REQUIRED)

# ---------------------------------------------------------------- frazil::proto
find_program(FRAZIL_FLATC flatc REQUIRED)
execute_process(COMMAND ${FRAZIL_FLATC} --version OUTPUT_VARIABLE _flatc_version OUTPUT_STRIP_TRAILING_WHITESPACE)
if(NOT _flatc_version MATCHES "2\\.0\\.8")
  # The generated headers must match the runtime headers (libflatbuffers-dev 2.0.8):
  # they static_assert on the version.
  message(WARNING "frazil: expected flatc 2.0.8, found '${_flatc_version}'")
endif()
find_path(FRAZIL_FLATBUFFERS_INCLUDE flatbuffers/flatbuffers.h REQUIRED)

set(_fbs common control engine frame stats status)
set(_gen_dir ${CMAKE_CURRENT_BINARY_DIR}/generated)
set(_gen_headers)
set(_fbs_files)
foreach(f IN LISTS _fbs)
  list(APPEND _fbs_files ${FRAZIL_PROTO_DIR}/v1/${f}.fbs)
  list(APPEND _gen_headers ${_gen_dir}/frazil/proto/v1/${f}_generated.h)
endforeach()
add_custom_command(
  OUTPUT ${_gen_headers}
  COMMAND ${FRAZIL_FLATC} --cpp --scoped-enums --cpp-std c++17 -o ${_gen_dir}/frazil/proto/v1 ${_fbs_files}
  DEPENDS ${_fbs_files}
  COMMENT "flatc: C++ headers of proto/v1"
  VERBATIM)
add_custom_target(frazil_proto_headers DEPENDS ${_gen_headers})

add_library(frazil_proto INTERFACE)
target_include_directories(frazil_proto INTERFACE ${_gen_dir} ${CMAKE_CURRENT_SOURCE_DIR}/include
  ${FRAZIL_FLATBUFFERS_INCLUDE})
target_compile_features(frazil_proto INTERFACE cxx_std_20)
add_dependencies(frazil_proto frazil_proto_headers)
add_library(frazil::proto ALIAS frazil_proto)

# ---------------------------------------------------------------- frazil::zenoh
find_program(FRAZIL_CARGO cargo HINTS $ENV{CARGO_HOME}/bin $ENV{HOME}/.cargo/bin REQUIRED)
file(GLOB _rs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.rs)
set(_zenoh_a ${FRAZIL_CARGO_TARGET_DIR}/release/libfrazil_zenoh.a)
add_custom_command(
  OUTPUT ${_zenoh_a}
  # --locked: build exactly the committed Cargo.lock (reproducible, and no silent upgrade
  # of zenoh's ~280 dependencies). Release even for Debug C++ builds: a debug zenoh is
  # slow and large, and nobody steps through it.
  COMMAND ${FRAZIL_CARGO} build --release --locked -j ${FRAZIL_CARGO_JOBS}
          --manifest-path ${CMAKE_CURRENT_SOURCE_DIR}/Cargo.toml --target-dir ${FRAZIL_CARGO_TARGET_DIR}
  DEPENDS ${_rs} ${CMAKE_CURRENT_SOURCE_DIR}/Cargo.toml ${CMAKE_CURRENT_SOURCE_DIR}/Cargo.lock
  COMMENT "cargo: frazil_zenoh (zenoh 1.10.2; about 4 minutes on 2 cores from scratch)"
  USES_TERMINAL
  VERBATIM)
add_custom_target(frazil_zenoh_cargo DEPENDS ${_zenoh_a})

add_library(frazil_zenoh_rs STATIC IMPORTED GLOBAL)
set_target_properties(frazil_zenoh_rs PROPERTIES IMPORTED_LOCATION ${_zenoh_a})
add_dependencies(frazil_zenoh_rs frazil_zenoh_cargo)

add_library(frazil_zenoh INTERFACE)
target_include_directories(frazil_zenoh INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/include)
# The Rust std inside the archive needs pthread, dl and libm from the C side.
target_link_libraries(frazil_zenoh INTERFACE frazil_zenoh_rs Threads::Threads ${CMAKE_DL_LIBS} m)
target_compile_features(frazil_zenoh INTERFACE cxx_std_20)
add_library(frazil::zenoh ALIAS frazil_zenoh)

# ---------------------------------------------------------------- tests
if(FRAZIL_TRANSPORT_TESTS)
  add_subdirectory(tests)
endif()
