# A project that uses an installed dse through its CMake package (issue 15): find_package(dse),
# link dse::core, plan one cycle. ctest builds and runs it (tests/cmake_consumer/run.cmake).
cmake_minimum_required(VERSION 3.18)
project(dse_consumer LANGUAGES CXX)

find_package(dse 0.1 REQUIRED)

add_executable(plan_one_cycle plan_one_cycle.cpp)
target_link_libraries(plan_one_cycle PRIVATE dse::core)
