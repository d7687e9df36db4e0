# Benchmarks: lungplan-bench times lungplan's steps; bench/run.py times the peers in the same run.
add_executable(lungplan-bench bench_main.cpp)
target_link_libraries(lungplan-bench PRIVATE lungplan::pipeline lungplan::export lungplan_warnings)
