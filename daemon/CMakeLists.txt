# r2dlidard, the capture daemon, arrives with issue 5; this layer is empty until then.
