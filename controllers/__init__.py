"""Pure numerical controllers (numpy/scipy only, no FMI imports): dead zone (Eqs. 19-22),
fuzzy basis (Eqs. 29-31), slow DSC controller (Eqs. 24-36), fast LQR controller (Eqs. 14,
55-58), reference trajectory. Values the paper leaves out: chosen_values.py."""
