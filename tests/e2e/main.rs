//! End-to-end tests against a real `asterism-server` on 127.0.0.1:0 with a
//! temporary SQLite file, over real HTTP and gRPC. One test binary (these
//! `mod` lines) to save link time.

mod bench_accuracy;
mod bench_fleet;
mod bench_vision;
mod connection_limits;
mod crash;
mod demo_laps;
mod deploy_units;
mod edge_real_frames;
mod edge_replay;
mod edge_ros2;
mod edge_sim;
mod failover;
mod failover_edits;
mod failover_surveys;
mod harness;
mod metrics;
mod page_browser;
mod page_fleet;
mod races;
mod rest_auth;
mod rest_maps;
mod rest_openapi;
mod rest_places;
mod rest_places_robots;
mod rest_robots;
mod rest_trajectory;
mod restart;
mod robot_pose;
mod services;
mod storage;
mod storage_outage;
mod stream_bad_input;
mod stream_connection;
mod stream_events;
mod stream_limits;
mod stream_pose;
mod surveys;
mod surveys_guards;
mod tls;
mod vda5050;
