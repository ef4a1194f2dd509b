"""Controllers that fly the drone: LQR, and receding-horizon MPC and LMPC."""
