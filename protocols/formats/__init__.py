"""Recording file formats, one module per format, beside the dispatcher that chooses among them by suffix.

dispatch      read_recording / write_recording: the format from the suffix; Git LFS pointers named
csvfile       CSV, one row per sample, sidecar JSON       (also the table -> Recording step of the others)
parquetfile   Parquet, the CSV columns
mcap_read     MCAP: ROS 2 profile and JSON channels       (layers: mcap_scan, ros2_cdr; mcap_write)
rosbag        rosbag2 folders (MCAP, sqlite3, split), .db3, ROS 1 .bag (rosbags)
c3d           C3D, markers and analog channels (ezc3d)
kinarm        KINARM: Dexterit-E exam .zip of C3D trials; exam_load .mat (through matlab)
matlab        MATLAB .mat, v5 (scipy.io) and v7.3 (h5py), paths var.field(k):column
nwb           NWB (pynwb): a recording, its epochs as trials and a fit, written and read back exactly
streams       what every message log shares: topic choice, alignment, TF, units, sign
tf            /tf and /tf_static chains, interpolated; the wrench rotated into the pose frame
units         --units and the units formats declare
"""
