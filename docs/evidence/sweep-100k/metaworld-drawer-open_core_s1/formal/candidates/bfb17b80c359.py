import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    first_obj_pos_to_target_pos_z_temperature = 0.0323
    first_obj_pos_to_target_pos_z_weight = 0.1057
    first_obj_pos_to_target_pos_z = first_obj_pos_to_target_pos_z_weight * np.exp(-np.abs(first_obj_pos[2] - target_pos[2]) / first_obj_pos_to_target_pos_z_temperature)
    hand_pos_to_first_obj_pos_y_temperature = 0.4815
    hand_pos_to_first_obj_pos_y_weight = 0.0401
    hand_pos_to_first_obj_pos_y = hand_pos_to_first_obj_pos_y_weight * np.exp(-np.abs(hand_pos[1] - first_obj_pos[1]) / hand_pos_to_first_obj_pos_y_temperature)
    gripper_open_weight = 0.3540
    gripper_open = gripper_open_weight * np.clip(observation[3], 0.0, 1.0)
    action_effort_weight = 0.0670
    action_effort = -action_effort_weight * np.mean(np.square(action))
    total = first_obj_pos_to_target_pos_z + hand_pos_to_first_obj_pos_y + gripper_open + action_effort
    return total, {"first_obj_pos_to_target_pos_z": first_obj_pos_to_target_pos_z, "hand_pos_to_first_obj_pos_y": hand_pos_to_first_obj_pos_y, "gripper_open": gripper_open, "action_effort": action_effort}
