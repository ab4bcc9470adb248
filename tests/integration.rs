//! The integration tests, one binary: each module below was its own test binary, and linking
//! the whole dependency tree once per file dominated a cold `cargo test`. `no_alloc` stays a
//! binary of its own: it installs a counting global allocator.
//!
//! New tests go in a file beside this one, declared here.

mod common;
mod common_sim;

mod bad_flags;
mod bad_input;
mod bad_runs;
mod bad_values;
mod cli_bags;
mod cli_check;
mod cli_collision;
mod cli_columns;
mod cli_contacts;
mod cli_estimate;
mod cli_estimate_many;
mod cli_excite;
mod cli_geometry;
mod cli_identify;
mod cli_model;
mod cli_newcomer;
mod cli_payload;
mod cli_simulate;
mod cli_simulate_any;
mod cli_simulate_files;
mod contact_pipeline;
mod data_safety;
mod docs_sync;
mod dynamics;
mod estimation;
mod estimator_faults;
mod identify_friction;
mod identify_realdata;
mod identify_scale;
mod identify_uncertainty;
mod large_models;
mod proptest_models;
mod reference;
mod regressor;
mod urdf_edge;
