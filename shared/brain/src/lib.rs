//! Network models built on snn: sPyBlocks gates, hippocampal memory, PPC.
