import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    hand_pos_to_first_obj_pos_temperature = 0.0360
    hand_pos_to_first_obj_pos_weight = 0.1990
    hand_pos_to_first_obj_pos = hand_pos_to_first_obj_pos_weight * np.exp(-np.linalg.norm(hand_pos - first_obj_pos) / hand_pos_to_first_obj_pos_temperature)
    first_obj_pos_to_target_pos_x_temperature = 0.0316
    first_obj_pos_to_target_pos_x_weight = 0.1488
    first_obj_pos_to_target_pos_x = first_obj_pos_to_target_pos_x_weight * np.exp(-np.abs(first_obj_pos[0] - target_pos[0]) / first_obj_pos_to_target_pos_x_temperature)
    hand_pos_to_target_pos_temperature = 0.0711
    hand_pos_to_target_pos_weight = 0.1502
    hand_pos_to_target_pos = hand_pos_to_target_pos_weight * np.exp(-np.linalg.norm(hand_pos - target_pos) / hand_pos_to_target_pos_temperature)
    gripper_open_weight = 0.0018
    gripper_open = gripper_open_weight * np.clip(observation[3], 0.0, 1.0)
    action_effort_weight = 0.0273
    action_effort = -action_effort_weight * np.mean(np.square(action))
    total = hand_pos_to_first_obj_pos + first_obj_pos_to_target_pos_x + hand_pos_to_target_pos + gripper_open + action_effort
    return total, {"hand_pos_to_first_obj_pos": hand_pos_to_first_obj_pos, "first_obj_pos_to_target_pos_x": first_obj_pos_to_target_pos_x, "hand_pos_to_target_pos": hand_pos_to_target_pos, "gripper_open": gripper_open, "action_effort": action_effort}
