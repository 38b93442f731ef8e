"""Electronic control units of the regenerative braking system: the driver model, the
powertrain controller and the component control units, one module each, all on
`cosim.node.Node`."""
