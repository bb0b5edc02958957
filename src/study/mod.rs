//! The paper's single-joint simulation study (section IV, Fig. 6).
