cmake_minimum_required(VERSION 3.25)
project(frazil_engine VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
# No -ffast-math: results must be bitwise reproducible and IEEE-exact across thread counts.
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")
# No contraction into FMA on any path (GCC contracts by default in C++): every
# instruction-set path rounds each operation as the scalar one does (docs/engine.md).
# -Wno-psabi: the kernels pass vector values between always-inline functions only.
add_compile_options(-ffp-contract=off -Wno-psabi)
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

find_package(OpenMP REQUIRED)
# HL: the dimension scales of result.h5's /series (H5DS, src/io/result_writer.cpp).
find_package(HDF5 REQUIRED COMPONENTS C HL)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(CLI11 CONFIG QUIET)
find_package(GTest REQUIRED)
# The Zenoh worker (`frazil-engine serve`). OFF builds the core, the CLI and its tests only
# (no Rust toolchain needed; the zenoh crate takes minutes to build from scratch).
option(FRAZIL_WITH_ZENOH "Build the Zenoh transport and the serve command" ON)

# Build facts recorded in every result file.
execute_process(COMMAND git -C ${CMAKE_SOURCE_DIR} rev-parse --short HEAD
  OUTPUT_VARIABLE FRAZIL_GIT_SHA OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
if(NOT FRAZIL_GIT_SHA)
  set(FRAZIL_GIT_SHA "unknown")
endif()
set(FRAZIL_SCHEMA_PATH ${CMAKE_SOURCE_DIR}/../proto/job.schema.json)
file(READ ${FRAZIL_SCHEMA_PATH} FRAZIL_JOB_SCHEMA_TEXT)
set(FRAZIL_COST_PROFILE_PATH ${CMAKE_SOURCE_DIR}/../proto/settle_cost_profile.json)
file(READ ${FRAZIL_COST_PROFILE_PATH} FRAZIL_COST_PROFILE_TEXT)
configure_file(src/build_info.cpp.in ${CMAKE_BINARY_DIR}/generated/build_info.cpp @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${FRAZIL_SCHEMA_PATH} ${FRAZIL_COST_PROFILE_PATH})

# The restitution models: one source each, found by the glob (adding a model is one file,
# issue 30). They register themselves from static initialisers, which the linker would
# drop from a static library that nothing references by name: so they are an object
# library whose objects every program linking frazil_core links directly.
file(GLOB FRAZIL_RESTITUTION_MODELS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/contact/restitution/*.cpp)
add_library(frazil_restitution_models OBJECT ${FRAZIL_RESTITUTION_MODELS})
target_include_directories(frazil_restitution_models PRIVATE include)
target_link_libraries(frazil_restitution_models PRIVATE nlohmann_json::nlohmann_json)
target_compile_options(frazil_restitution_models PRIVATE -Wall -Wextra)

add_library(frazil_core STATIC
  ${CMAKE_BINARY_DIR}/generated/build_info.cpp
  src/contact/cor_table.cpp
  src/contact/restitution.cpp
  src/contact/impact_histogram.cpp
  src/job.cpp
  src/job_input.cpp
  src/job_schema.cpp
  src/insertion.cpp
  src/contact_carry.cpp
  src/neighbor/pair_list.cpp
  src/neighbor/contact_list.cpp
  src/state.cpp
  src/simulation.cpp
  src/slab_sweep.cpp
  src/sweep_schedule.cpp
  src/pair_forces.cpp
  src/skin_monitor.cpp
  src/diagnostics.cpp
  src/simd/dispatch.cpp
  src/pair_lanes.cpp
  src/integration.cpp
  src/impact.cpp
  src/impact_tally.cpp
  src/io/h5_file.cpp
  src/io/result_writer.cpp
  src/io/checkpoint.cpp
  src/io/provenance.cpp
  src/landing_forecast.cpp
  src/progress_trace.cpp
  src/settle_cost_profile.cpp
  src/run_driver.cpp
  src/bench/cases.cpp
)
target_include_directories(frazil_core PUBLIC include PRIVATE src)
target_link_libraries(frazil_core PUBLIC OpenMP::OpenMP_CXX nlohmann_json::nlohmann_json
  ${HDF5_C_HL_LIBRARIES} ${HDF5_C_LIBRARIES})
target_include_directories(frazil_core PUBLIC ${HDF5_C_INCLUDE_DIRS})
target_compile_options(frazil_core PRIVATE -Wall -Wextra)
target_sources(frazil_core INTERFACE $<TARGET_OBJECTS:frazil_restitution_models>)

add_executable(frazil-engine apps/frazil_engine.cpp apps/bench_command.cpp)
target_link_libraries(frazil-engine PRIVATE frazil_core)
enable_testing()
if(FRAZIL_WITH_ZENOH)
  add_subdirectory(transport)
  # The worker: the core plus the transport; the core itself knows nothing of Zenoh.
  add_library(frazil_worker STATIC
    worker/job_envelope.cpp
    worker/frame_publisher.cpp
    worker/engine_worker.cpp
    worker/file_shelf.cpp
    worker/input_fetch.cpp
    worker/sha256.cpp
    worker/message_mac.cpp
  )
  target_include_directories(frazil_worker PUBLIC worker)
  find_package(OpenSSL REQUIRED)  # SHA-256 of the files over the fabric; HMAC of statuses and statistics
  target_link_libraries(frazil_worker PUBLIC frazil_core frazil::zenoh frazil::proto OpenSSL::Crypto)
  target_compile_options(frazil_worker PRIVATE -Wall -Wextra)
  target_sources(frazil-engine PRIVATE apps/serve_command.cpp)
  target_compile_definitions(frazil-engine PRIVATE FRAZIL_WITH_ZENOH=1)
  target_link_libraries(frazil-engine PRIVATE frazil_worker)
endif()
if(TARGET CLI11::CLI11)
  target_link_libraries(frazil-engine PRIVATE CLI11::CLI11)
endif()

add_executable(frazil_tests
  tests/test_cor_table.cpp
  tests/test_restitution.cpp
  tests/test_impact.cpp
  tests/test_job.cpp
  tests/test_pair_list.cpp
  tests/test_friction.cpp
  tests/test_settling.cpp
  tests/test_io.cpp
  tests/test_branch.cpp
  tests/test_bounds.cpp
  tests/test_contact_lanes.cpp
  tests/test_impact_histogram.cpp
  tests/test_progress_eta.cpp
)
target_link_libraries(frazil_tests PRIVATE frazil_core GTest::gtest_main)
target_compile_definitions(frazil_tests PRIVATE
  FRAZIL_PROTO_DIR="${CMAKE_SOURCE_DIR}/../proto"
  FRAZIL_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/tests/data"
  FRAZIL_ENGINE_BIN="${CMAKE_BINARY_DIR}/bin/frazil-engine")
include(GoogleTest)
gtest_discover_tests(frazil_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)

# The mutation check of ContactLanes.EveryPathGivesTheBitsOfContactForce: the same test
# against a law whose 4-wide (AVX2) instantiation has its normal force one ulp off
# (FRAZIL_MUTATE_LANES in contact_kernels.hpp). It passes only if the test reports the
# difference (or, on a CPU without AVX2, says there is no such path to mutate).
add_executable(frazil_mutation_tests tests/test_contact_lanes.cpp src/pair_lanes.cpp)
target_include_directories(frazil_mutation_tests PRIVATE src)
target_compile_definitions(frazil_mutation_tests PRIVATE FRAZIL_MUTATE_LANES=4)
target_link_libraries(frazil_mutation_tests PRIVATE frazil_core GTest::gtest_main)
add_test(NAME ContactLanes.MutationIsCaught
  COMMAND frazil_mutation_tests --gtest_filter=ContactLanes.EveryPathGivesTheBitsOfContactForce)
set_tests_properties(ContactLanes.MutationIsCaught PROPERTIES
  PASS_REGULAR_EXPRESSION "differs from contact_force on the avx2 path;no avx2 path on this CPU")
