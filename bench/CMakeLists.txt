# C++ benchmarks (targets are added by their issues; make bench runs them)
