"""Sliding variables, switching laws, gains, nominal laws and the DNN-ISM controllers (Ch. 5-6)."""
