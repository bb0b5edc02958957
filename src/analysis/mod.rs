//! Frequency-domain and sampled-data analysis of the joint loops (paper Fig. 5).
