"""The method: what a real robot runs, importing only the ports it depends on."""
