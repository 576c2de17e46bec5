# Transport tests: real Zenoh sessions on 127.0.0.1, no mocks.
find_package(GTest REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
enable_testing()
include(GoogleTest)

# The v1 examples decode to their .json and re-encode to identical bytes (C++ side of the
# cross-language check; tests/proto/test_wire_examples.py is the Python side).
add_executable(frazil_wire_tests wire_examples_test.cpp)
target_link_libraries(frazil_wire_tests PRIVATE frazil::proto nlohmann_json::nlohmann_json GTest::gtest_main)
target_compile_definitions(frazil_wire_tests PRIVATE FRAZIL_WIRE_EXAMPLES_DIR="${FRAZIL_PROTO_DIR}/examples/wire")
gtest_discover_tests(frazil_wire_tests DISCOVERY_TIMEOUT 60)

# Two C++ sessions in one process: pub/sub, queryable/get, liveliness, errors.
add_executable(frazil_zenoh_tests zenoh_session_test.cpp free_port.hpp)
target_link_libraries(frazil_zenoh_tests PRIVATE frazil::zenoh frazil::proto GTest::gtest_main)
gtest_discover_tests(frazil_zenoh_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120)

# The C++ half of the C++ -> Python loopback test (tests/proto/test_zenoh_loopback.py
# starts it; FRAZIL_LOOPBACK_BIN tells pytest where it is).
add_executable(frazil-zenoh-loopback loopback_engine.cpp)
target_link_libraries(frazil-zenoh-loopback PRIVATE frazil::zenoh frazil::proto)
