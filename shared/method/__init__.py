"""What a real robot runs: the method, over the ports it depends on."""
