import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    gripper_open_weight = 0.3134
    gripper_open = gripper_open_weight * np.clip(observation[3], 0.0, 1.0)
    action_effort_weight = 0.0680
    action_effort = -action_effort_weight * np.mean(np.square(action))
    first_obj_pos_to_target_pos_y_temperature = 0.1756
    first_obj_pos_to_target_pos_y_weight = 0.1406
    first_obj_pos_to_target_pos_y = first_obj_pos_to_target_pos_y_weight * np.exp(-np.abs(first_obj_pos[1] - target_pos[1]) / first_obj_pos_to_target_pos_y_temperature)
    total = gripper_open + action_effort + first_obj_pos_to_target_pos_y
    return total, {"gripper_open": gripper_open, "action_effort": action_effort, "first_obj_pos_to_target_pos_y": first_obj_pos_to_target_pos_y}
