"""Recording file formats, one module per format, beside the dispatcher that chooses among them by suffix.

csvfile, parquetfile   per-sample tables with a sidecar JSON
mcap_read, mcap_write  MCAP (ROS 2 profile and JSON channels); mcap_scan, ros2_cdr are its layers
"""
