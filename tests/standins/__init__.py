"""C stand-ins for vendor sensor SDKs (Kinect20.dll, k4a + k4abt), compiled by the tests with gcc."""
