not agent data
