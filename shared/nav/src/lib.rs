//! Navigation: world files, the global-planner controller (SPEC §5), memory sweep.
