import warp as wp

wp.config.quiet = True
wp.config.log_level = wp.LOG_WARNING  # warp 1.19's switch: no module-load lines in test output
