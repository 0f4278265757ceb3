lidar_pose: [12.0, 0.0, 1.9, 0.0, 0.0, 0.0]
vehicles: {}
