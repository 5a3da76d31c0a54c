import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    first_obj_pos_to_target_pos_y_temperature = 0.0295
    first_obj_pos_to_target_pos_y_weight = 0.1606
    first_obj_pos_to_target_pos_y = first_obj_pos_to_target_pos_y_weight * np.exp(-np.abs(first_obj_pos[1] - target_pos[1]) / first_obj_pos_to_target_pos_y_temperature)
    gripper_open_weight = 0.1536
    gripper_open = gripper_open_weight * np.clip(observation[3], 0.0, 1.0)
    action_effort_weight = 0.0916
    action_effort = -action_effort_weight * np.mean(np.square(action))
    hand_pos_to_first_obj_pos_temperature = 0.3197
    hand_pos_to_first_obj_pos_weight = 0.1856
    hand_pos_to_first_obj_pos = hand_pos_to_first_obj_pos_weight * np.exp(-np.linalg.norm(hand_pos - first_obj_pos) / hand_pos_to_first_obj_pos_temperature)
    total = first_obj_pos_to_target_pos_y + gripper_open + action_effort + hand_pos_to_first_obj_pos
    return total, {"first_obj_pos_to_target_pos_y": first_obj_pos_to_target_pos_y, "gripper_open": gripper_open, "action_effort": action_effort, "hand_pos_to_first_obj_pos": hand_pos_to_first_obj_pos}
