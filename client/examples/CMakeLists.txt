# Builds the example planner against an installed stereoflow:
#   cmake -S <prefix>/share/stereoflow/examples/planner -B build -DCMAKE_PREFIX_PATH=<prefix>
cmake_minimum_required(VERSION 3.16)
project(stereoflow_example_planner LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
find_package(stereoflow 0.1 REQUIRED)
add_executable(planner planner.cpp)
target_link_libraries(planner PRIVATE stereoflow::client)
