# The C++ example as an outside project of the installed library (tools/install-c.sh PREFIX):
#   cmake -S bindings/c/examples/cpp -B build -DCMAKE_PREFIX_PATH=PREFIX && cmake --build build
#   ./build/factorize
cmake_minimum_required(VERSION 3.16)
project(vidm_factorize LANGUAGES CXX)
find_package(vidm 0.1 REQUIRED)
add_executable(factorize factorize.cpp)
target_compile_features(factorize PRIVATE cxx_std_17)
target_link_libraries(factorize PRIVATE vidm::vidm)
