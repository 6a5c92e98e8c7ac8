# frictwin's native guard (guard.c): built by `frictwin build` (orchestrator/cosim/guard.py),
# loaded with ctypes from build/libfrictwin_guard.so.
cmake_minimum_required(VERSION 3.10)
project(frictwin_guard C)
add_library(frictwin_guard SHARED guard.c)
set_target_properties(frictwin_guard PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON)
target_compile_options(frictwin_guard PRIVATE -O2 -Wall -Wextra)
