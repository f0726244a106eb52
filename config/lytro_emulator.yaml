# Lytro camera emulator (glassloc_sim lytro_emulator). Not a ROS node: `lytro_emulator --config <this file>`
# reads the section below (the ros__parameters layout keeps every file in config/ in one shape). Command-line
# options override it. It only ever binds loopback addresses.
lytro_emulator:
  ros__parameters:
    host: "127.0.0.1"
    port: 5678
    width: 320             # kept view size of the synthetic source (7x7 views); the raw is 10x (328 + 0) px
    depth: 0.45            # synthetic textured plane depth (m)
    noise_std: 0.0
    chunk_limit: 65536
    drop_after_bytes: -1   # -1: never drop
    drop_times: 0
    corrupt_chunk: -1      # -1: never corrupt
    corrupt_times: 0
    delay: 0.0
