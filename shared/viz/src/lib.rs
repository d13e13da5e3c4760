//! PNG rendering: maps and spike rasters.
