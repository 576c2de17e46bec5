# Builds and tests engine/transport on its own, without the engine (and its HDF5, Eigen,
# OpenMP dependencies):
#   cmake -S engine/transport/tests/standalone -B /tmp/frazil-transport -G Ninja
#   cmake --build /tmp/frazil-transport && ctest --test-dir /tmp/frazil-transport --output-on-failure
# It includes transport exactly the way engine/CMakeLists.txt does, so it also checks
# that the add_subdirectory() integration works.
cmake_minimum_required(VERSION 3.25)
project(frazil_transport_standalone LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
enable_testing()
add_subdirectory(${CMAKE_CURRENT_SOURCE_DIR}/../.. transport)
