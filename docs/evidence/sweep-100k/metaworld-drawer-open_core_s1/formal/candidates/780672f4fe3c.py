import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    hand_pos_to_first_obj_pos_y_temperature = 0.0547
    hand_pos_to_first_obj_pos_y_weight = 0.0929
    hand_pos_to_first_obj_pos_y = hand_pos_to_first_obj_pos_y_weight * np.exp(-np.abs(hand_pos[1] - first_obj_pos[1]) / hand_pos_to_first_obj_pos_y_temperature)
    hand_pos_to_target_pos_x_temperature = 0.3317
    hand_pos_to_target_pos_x_weight = 0.0409
    hand_pos_to_target_pos_x = hand_pos_to_target_pos_x_weight * np.exp(-np.abs(hand_pos[0] - target_pos[0]) / hand_pos_to_target_pos_x_temperature)
    action_effort_weight = 0.0174
    action_effort = -action_effort_weight * np.mean(np.square(action))
    first_obj_pos_to_target_pos_temperature = 0.3137
    first_obj_pos_to_target_pos_weight = 0.0689
    first_obj_pos_to_target_pos = first_obj_pos_to_target_pos_weight * np.exp(-np.linalg.norm(first_obj_pos - target_pos) / first_obj_pos_to_target_pos_temperature)
    total = hand_pos_to_first_obj_pos_y + hand_pos_to_target_pos_x + action_effort + first_obj_pos_to_target_pos
    return total, {"hand_pos_to_first_obj_pos_y": hand_pos_to_first_obj_pos_y, "hand_pos_to_target_pos_x": hand_pos_to_target_pos_x, "action_effort": action_effort, "first_obj_pos_to_target_pos": first_obj_pos_to_target_pos}
