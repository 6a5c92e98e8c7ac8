# frictwin's native libraries, built by `frictwin build` (orchestrator/cosim/supervision/guard.py) and
# loaded with ctypes from build/: the guard (guard.c, names a crashing FMU call; fmi_logger.c,
# the FMI 1.0/2.0 logger callback), the
# stepping kernel (kernel.c, the per-step loop; orchestrator/cosim/run/kernel.py), the record
# layout (records.c, a batch of JSON messages as MCAP records; orchestrator/logs/messages.py)
# and the study metrics' inner loops (metrics.c; orchestrator/studies/native.py).
cmake_minimum_required(VERSION 3.10)
project(frictwin_guard C)
add_library(frictwin_guard SHARED guard.c fmi_logger.c)
set_target_properties(frictwin_guard PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON)
target_compile_options(frictwin_guard PRIVATE -O2 -Wall -Wextra)
add_library(frictwin_kernel SHARED kernel.c)
set_target_properties(frictwin_kernel PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON)
# -ffp-contract=off: no fused multiply-adds, so a transfer rounds as the Python path's does
target_compile_options(frictwin_kernel PRIVATE -O2 -Wall -Wextra -ffp-contract=off -fno-fast-math)
find_package(Threads REQUIRED)
target_link_libraries(frictwin_kernel m Threads::Threads)
add_library(frictwin_records SHARED records.c)
set_target_properties(frictwin_records PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON)
target_compile_options(frictwin_records PRIVATE -O2 -Wall -Wextra)
add_library(frictwin_metrics SHARED metrics.c)
set_target_properties(frictwin_metrics PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON)
# the bits of the numpy code it replaces: no fused multiply-adds, no reassociation; -O3 vectorises
# the element-wise loops (the chattering rows' scaling and power: 0.26 -> 0.23 ms), the same bits
target_compile_options(frictwin_metrics PRIVATE -O3 -Wall -Wextra -ffp-contract=off -fno-fast-math)
target_link_libraries(frictwin_metrics m)
