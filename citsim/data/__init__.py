"""Recorded driving data (NGSIM, highD, CS-LSTM/PiP .mat files) converted into citsim's dataset format."""
