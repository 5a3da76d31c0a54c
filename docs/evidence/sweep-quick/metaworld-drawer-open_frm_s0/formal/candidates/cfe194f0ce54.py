import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    first_obj_pos_to_target_pos_y_temperature = 0.0263
    first_obj_pos_to_target_pos_y_weight = 0.2145
    first_obj_pos_to_target_pos_y = first_obj_pos_to_target_pos_y_weight * np.exp(-np.abs(first_obj_pos[1] - target_pos[1]) / first_obj_pos_to_target_pos_y_temperature)
    gripper_open_weight = 0.2853
    gripper_open = gripper_open_weight * np.clip(observation[3], 0.0, 1.0)
    action_effort_weight = 0.0781
    action_effort = -action_effort_weight * np.mean(np.square(action))
    total = first_obj_pos_to_target_pos_y + gripper_open + action_effort
    return total, {"first_obj_pos_to_target_pos_y": first_obj_pos_to_target_pos_y, "gripper_open": gripper_open, "action_effort": action_effort}
