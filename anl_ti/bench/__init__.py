"""`anl bench ...`: each speed figure measured against a reference run side by side."""
